import re

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hdb_collab.core import DatabaseConfig, Demonstration, HierarchicalDatabase, synthesise
from hdb_collab.core.demonstrations import DemonstrationError
from hdb_collab.core.methods import METHODS, HDBMethod, MeanDemonstrationMethod, make_method, method_arguments


def test_hdb_method_answers_with_the_recognised_robot_path(database, demos):
    method = HDBMethod().use(database)
    for state in demos[2].human[:60]:
        method.observe(state)
    prediction = method.predict(demos[2].robot[59])
    result = method.recogniser.recognise()
    np.testing.assert_array_equal(prediction.robot_path.points, result.robot_path.points)
    np.testing.assert_array_equal(prediction.human_path, result.human_path_states[:, 0::2])
    method.reset()
    with pytest.raises(RuntimeError, match="no human state observed yet"):
        method.predict(demos[2].robot[0])


def test_a_fitted_hdb_method_equals_one_using_the_same_database(demos):
    config = DatabaseConfig(min_node_size=10, max_levels=6)
    fitted = HDBMethod(database=config).fit(demos)
    db = HierarchicalDatabase(config).fit(demos)
    for level_a, level_b in zip(fitted.db.levels, db.levels, strict=True):
        np.testing.assert_array_equal(level_a.labels, level_b.labels)


def test_model_demonstrations_round_trip(database, demos):
    restored = database.demonstrations()
    assert [d.name for d in restored] == [d.name for d in demos]
    for a, b in zip(restored, demos, strict=True):
        np.testing.assert_array_equal(a.human, b.human)
        np.testing.assert_array_equal(a.robot, b.robot)


def test_mean_method_reads_the_mean_demo_at_the_elapsed_time(demos):
    method = MeanDemonstrationMethod().fit(demos)
    start = np.mean([d.robot_positions[0] for d in demos], axis=0)
    end = np.mean([d.robot_positions[-1] for d in demos], axis=0)
    method.observe(demos[0].human[0])
    path = method.predict(demos[0].robot[0]).robot_path
    np.testing.assert_allclose(path.points[0], start, atol=1e-9)
    np.testing.assert_allclose(path.goal, end, atol=1e-9)
    assert path.duration == pytest.approx(np.mean([d.duration for d in demos]))
    for state in demos[0].human[1:]:
        method.observe(state)
    for _ in range(1000):
        method.observe(demos[0].human[-1])
    late = method.predict(demos[0].robot[-1]).robot_path
    assert late.duration == 0.0
    np.testing.assert_allclose(late.goal, end, atol=1e-9)


def straight_robot_demos():
    """Robots moving at constant speed from their own start to their own end, over 1, 1.5 and 2 s: their
    mean over phase is the straight line from the mean start to the mean end, exactly, at any phase."""
    demos = []
    ends = [(101, [0.0, 1.0], [2.0, -1.0]), (151, [0.5, 0.0], [3.0, 1.0]), (201, [1.0, 2.0], [4.0, 0.0])]
    for i, (n, start, end) in enumerate(ends):
        s = np.linspace(0.0, 1.0, n)[:, None]
        robot = np.array(start) + s * (np.array(end) - np.array(start))
        human = np.column_stack([np.sin(3 * s[:, 0]), s[:, 0] ** 2])
        demos.append(Demonstration.from_positions(f"line{i}", human, robot, 0.01, ("x", "y"), ("j1", "j2")))
    return demos


@pytest.mark.parametrize("phase", [0.2, 0.5, 0.8])
def test_the_mean_method_reads_the_mean_demo_at_elapsed_time_over_the_mean_duration(phase):
    """Phase = elapsed time / mean training duration (1.5 s), not its square nor the sample count; the
    path runs from there along the mean demo to its end, over the mean duration's remaining share."""
    demos = straight_robot_demos()
    start, end = np.array([0.5, 1.0]), np.array([3.0, 0.0])  # the mean start and end
    method = MeanDemonstrationMethod().fit(demos)
    observed = round(phase * 1.5 / 0.01) + 1  # the first observed sample is at elapsed time 0
    for state in demos[2].human[:observed]:
        method.observe(state)
    path = method.predict(demos[2].robot[observed - 1]).robot_path
    np.testing.assert_allclose(path.points[0], start + phase * (end - start), atol=1e-12)
    np.testing.assert_allclose(path.points, start + (phase + path.times[:, None] / 1.5) * (end - start), atol=1e-12)
    np.testing.assert_allclose(path.goal, end, atol=1e-12)
    assert path.duration == pytest.approx((1.0 - phase) * 1.5, rel=1e-12)


def test_the_mean_method_refuses_a_curve_of_fewer_than_two_phases():
    """With one phase sample its mean curve was the start alone, and it answered 'stay there' to the end."""
    with pytest.raises(ValueError, match="phase_samples must be at least 2"):
        MeanDemonstrationMethod(phase_samples=1)


def test_unknown_methods_are_named():
    with pytest.raises(
        ValueError,
        match="unknown method 'magic'; registered methods: hdb, hdb_no_human, hdb_track, hdb_track_no_human, ip, "
        "ip_mixture, ip_no_human, mean",
    ):
        make_method("magic")


def test_method_options_set_hyper_parameters_and_keep_the_other_defaults():
    from hdb_collab.core.interaction_primitives import IPConfig
    from hdb_collab.core.tracking import TrackingConfig

    arguments = method_arguments("hdb_track", ["blend_tasks=1", " sharpness = 2 ", "robot_noise_levels=[0.1, 1.0]"])
    assert arguments == {
        "tracking": TrackingConfig(blend_tasks=1, sharpness=2.0, robot_noise_levels=(0.1, 1.0)),
    }
    # hdb_track's database holds only the root: a field set there keeps that default.
    database = method_arguments("hdb_track", ["min_node_size=50"])["database"]
    assert (database.min_node_size, database.max_levels) == (50, make_method("hdb_track").database_config.max_levels)
    assert make_method("hdb_track", **arguments).config.blend_tasks == 1
    assert method_arguments("hdb_track_no_human", ["blend_tasks=2"])["tracking"].use_human is False
    with pytest.raises(ValueError, match="hdb_track_no_human fixes use_human: an option cannot set it"):
        method_arguments("hdb_track_no_human", ["use_human=True"])  # was accepted, and then overridden
    assert method_arguments("hdb_track_no_human", ["use_human=False"])["tracking"].use_human is False
    assert method_arguments("ip", ["n_basis=10"]) == {"config": IPConfig(n_basis=10)}
    assert method_arguments("ip_mixture", ["selection_noise=0.3"]) == {"selection_noise": 0.3}
    assert method_arguments("hdb", ["recognition.window=6", "solver=exhaustive"])["recognition"].solver == "exhaustive"
    assert method_arguments("mean", ["", "  "]) == {}


@pytest.mark.parametrize(
    ("options", "reason"),
    [
        (["blend_tasks"], "expected field=value"),
        (["blend_task=1"], "'blend_task' is not a setting of it; settings: blend_tasks, "),
        (["blend_tasks=1.5"], "expected a value of type int"),
        (["blend_tasks=True"], "expected a value of type int"),
        (["sharpness=steep"], "expected a value of type float"),
        # a tuple not quoted in the ROS parameter arrives split at its commas: the reason says so
        (["step_log_probs=(-0.5", "0.0", "-0.5)"], "expected a value of type tuple (split at a comma? quote"),
        (["0.0)", "step_log_probs=(-0.5"], "'0.0)': expected field=value (split at a comma?"),
        (["blend_tasks=0"], "blend_tasks must be at least 1, got 0"),
        (["seed=1"], None),  # a DatabaseConfig field, named once: accepted
    ],
)
def test_unusable_method_options_are_refused_with_the_reason(options, reason):
    if reason is None:
        assert method_arguments("hdb_track", options)["database"].seed == 1
        return
    with pytest.raises(ValueError, match=re.escape(reason)):
        method_arguments("hdb_track", options)


@pytest.mark.parametrize(
    ("name", "option", "reason"),
    [
        (
            "ip_mixture",
            "selection_noise=0.0",
            "ip_mixture options ['selection_noise']: selection_noise must be positive",
        ),
        ("mean", "phase_samples=1", "mean options ['phase_samples']: phase_samples must be at least 2"),
    ],
)
def test_an_unusable_constructor_argument_is_refused_with_the_options(name, option, reason):
    """Only the dataclass fields were checked: hdb_evaluate ran, and its workers raised a traceback."""
    with pytest.raises(ValueError, match=re.escape(reason)):
        method_arguments(name, [option])


@pytest.mark.parametrize("name", sorted(METHODS))
def test_every_method_refuses_a_bad_state_by_name_and_keeps_answering(name, demos):
    """A NaN or wrong-sized state is refused with its name, and the method's state is left intact."""
    method = make_method(name).fit(demos[:-1])
    test = demos[-1]
    for state in test.human[:40]:
        method.observe(state)
    before = method.predict(test.robot[39]).robot_path.points
    nan = test.human[40].copy()
    nan[0] = np.nan
    for bad, message in ((nan, "human state contains NaN"), (test.human[40, :2], r"human state has shape \(2,\)")):
        with pytest.raises(ValueError, match=message):
            method.observe(bad)
    np.testing.assert_array_equal(method.predict(test.robot[39]).robot_path.points, before)
    bad_robot = test.robot[39].copy()
    bad_robot[1] = np.nan
    for bad, message in (
        (bad_robot, "robot state contains NaN"),
        (test.robot[39, :3], r"robot state has shape \(3,\)"),
    ):
        with pytest.raises(ValueError, match=message):  # also by the methods that do not read it
            method.predict(bad)
    method.observe(test.human[40])
    assert np.all(np.isfinite(method.predict(test.robot[40]).robot_path.points))


@pytest.mark.parametrize("name", sorted(METHODS))
def test_every_method_used_before_fit_says_so(name, demos):
    """hdb's predict, hdb_no_human's and mean's observe and predict raised AttributeError on a missing attribute."""
    method = make_method(name)
    with pytest.raises(RuntimeError, match="not fitted"):
        method.observe(demos[0].human[0])
    with pytest.raises(RuntimeError, match="not fitted"):
        method.predict(demos[0].robot[0])


@pytest.mark.parametrize("far", [np.full(4, 1e155), np.array([4e153, 0.0, 0.0, 0.0])])
@pytest.mark.parametrize("name", ["hdb", "hdb_track", "ip", "ip_mixture"])
def test_a_human_state_too_far_to_compare_is_refused_and_the_state_kept(name, far, demos):
    """Finite, but its squared distance to everything overflows: hdb answered 'no allowed node sequence',
    hdb_track lost every alignment state (IndexError from then on) and ip divided by a phase of 0; a
    little nearer (4e153), ip's warping costs still overflowed, to the same ZeroDivisionError."""
    method = make_method(name).fit(demos[:-1])
    test = demos[-1]
    for state in test.human[:40]:
        method.observe(state)
    before = method.predict(test.robot[39]).robot_path.points
    with pytest.raises(ValueError, match="human state is too far from the demonstrations to compare"):
        method.observe(far)
    np.testing.assert_array_equal(method.predict(test.robot[39]).robot_path.points, before)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_fitting_again_forgets_what_was_observed(name, demos):
    """ip, ip_no_human and mean answered from the states observed before the new fit as well."""
    refitted = make_method(name).fit(demos[:-1])
    for state in demos[-1].human[:80]:
        refitted.observe(state)
    fresh = make_method(name).fit(demos[:-1])
    answers = []
    for method in (refitted.fit(demos[:-1]), fresh):
        for state in demos[-1].human[:10]:
            method.observe(state)
        answers.append(method.predict(demos[-1].robot[9]).robot_path.points)
    np.testing.assert_array_equal(answers[0], answers[1])


@pytest.mark.parametrize("name", sorted(METHODS))
def test_a_method_keeps_no_view_of_the_callers_state(name, demos):
    """ip and ip_mixture kept a view of each observed array: a caller refilling one buffer per sample
    left every stored observation equal to the last (on LASA-like data, a goal 0.14 off)."""
    answers = []
    for refill in (False, True):
        method = make_method(name).fit(demos[:-1])
        buffer = np.empty(demos[-1].human.shape[1])
        for state in demos[-1].human[:60]:
            buffer[:] = state
            method.observe(buffer if refill else state.copy())
        answers.append(method.predict(demos[-1].robot[59]).robot_path.points)
    np.testing.assert_array_equal(answers[0], answers[1])


def test_a_demonstration_keeps_arrays_of_its_own_and_leaves_the_callers_writable(demos):
    human, robot = demos[0].human.copy(), demos[0].robot.copy()
    demo = Demonstration("d", human, robot, demos[0].period, demos[0].human_axes, demos[0].joint_names)
    human[0, 0] = 1e6  # the caller's array: still writable, and the demonstration's is not it
    assert demo.human[0, 0] == demos[0].human[0, 0] and not demo.human.flags.writeable


@pytest.mark.parametrize("magnitude", [1e151, -1e160])
def test_a_demonstration_too_large_to_square_is_refused_by_name(magnitude, demos):
    """Values above 1e154 were taken: the scaler's std was inf, the model written and then refused on
    load, hdb_track's fit failed with 'attempt to get argmax of an empty sequence'."""
    robot = demos[0].robot.copy()
    robot[3, 2] = magnitude
    with pytest.raises(
        DemonstrationError, match=r"'d': robot states has a value of magnitude .* \(sample 3, column 2\), above 1e\+150"
    ):
        Demonstration("d", demos[0].human, robot, demos[0].period, demos[0].human_axes, demos[0].joint_names)


def _edge_demos(seed: int, n_demos: int, kind: str, magnitude: int) -> list[Demonstration]:
    """A few short demonstrations of one kind, at ``10**magnitude`` units: smooth, noisy, motionless (each
    robot holding its own position), stepwise (many ties), or with samples repeated."""
    rng = np.random.default_rng(seed)
    scale, demos = 10.0**magnitude, []
    for i in range(n_demos):
        n = int(rng.choice([2, 3, 5, 12, 40]))
        s = np.linspace(0.0, 1.0, n)[:, None]
        if kind == "smooth":
            human, robot = s * rng.normal(size=2) + 0.1 * np.sin(3 * s), s**2 * rng.normal(size=1)
        elif kind == "noisy":
            human, robot = rng.normal(size=(n, 2)), rng.normal(size=(n, 1))
        elif kind == "motionless":
            human, robot = np.full((n, 2), 0.3), np.full((n, 1), rng.choice([0.0, 0.7, 1.0]))
        elif kind == "steps":
            human, robot = np.round(2 * rng.random((n, 2))), np.round(2 * rng.random((n, 1)))
        else:
            human = np.repeat(rng.normal(size=((n + 2) // 3, 2)), 3, axis=0)[:n]
            robot = human[:, :1]
        demos.append(Demonstration.from_positions(f"d{i}", scale * human, scale * robot, 0.01, ("x", "y"), ("j",)))
    return demos


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_demos=st.integers(1, 4),
    kind=st.sampled_from(["smooth", "noisy", "motionless", "steps", "repeated"]),
    magnitude=st.integers(-6, 6),
    observed=st.integers(1, 100),
)
@example(seed=10, n_demos=4, kind="motionless", magnitude=4, observed=10)  # ip_mixture, hdb_track: LinAlgError
@example(seed=6, n_demos=4, kind="motionless", magnitude=4, observed=10)  # identical: ip NaN, hdb_track LinAlgError
@example(seed=0, n_demos=1, kind="smooth", magnitude=0, observed=10)  # one demonstration: ip NaN
def test_every_method_answers_edge_demonstrations_or_refuses_them_by_name(seed, n_demos, kind, magnitude, observed):
    """Short, single, motionless, tied or repeated demonstrations at any scale: a finite answer that
    synthesises, or a DemonstrationError naming what the method cannot use (IP's DMP needs 3 samples, the
    mixture two demonstrations of a task)."""
    demos = _edge_demos(seed, n_demos, kind, magnitude)
    test = demos[-1]
    k = min(observed, len(test))
    for name in sorted(METHODS):
        try:
            method = make_method(name).fit(demos)
        except DemonstrationError:
            assert name.startswith("ip")
            continue
        for j in range(observed):
            method.observe(test.human[min(j, len(test) - 1)])
        path = method.predict(test.robot[k - 1]).robot_path
        trajectory = synthesise(path, test.robot_positions[k - 1], test.period)
        assert np.all(np.isfinite(trajectory.positions)), name
