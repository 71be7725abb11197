import gc
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hdb_collab.core import TimedPath, synthesise, tracking
from hdb_collab.core.demonstrations import Demonstration
from hdb_collab.core.methods import make_method
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.core.tracking import HDBTrackMethod, TrackingConfig, _group_log_sum
from hdb_collab.datasets import load_pair
from hdb_collab.datasets.series import min_jerk


@pytest.fixture
def method(database):
    return HDBTrackMethod().use(database)


def observe(method, demo, count):
    method.reset()
    for state in demo.human[:count]:
        method.observe(state)


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.8])
def test_observing_a_training_demo_reproduces_its_robot_movement(database, demos, fraction):
    """With weights that pick the best-fitting demonstration, its robot movement comes back."""
    method = HDBTrackMethod(TrackingConfig(sharpness=500.0, emission_scale=0.3, demo_beam=np.inf)).use(database)
    for j, demo in enumerate(demos):
        k = int(fraction * len(demo))
        observe(method, demo, k)
        prediction = method.predict(demo.robot[k - 1])
        weights = np.array(prediction.info["weights"])
        best = int(np.argmax(weights))
        assert prediction.info["demonstrations"][best] == j and weights[best] > 0.5
        assert abs(prediction.info["indices"][best] - (k - 1)) <= 2
        trajectory = synthesise(prediction.robot_path, demo.robot_positions[k - 1], demo.period)
        own = arc_length_mse(trajectory.positions, demo.robot_positions[k - 1 :])
        others = [
            arc_length_mse(d.robot_positions[k - 1 :], demo.robot_positions[k - 1 :]) for d in demos if d is not demo
        ]
        assert own < 0.1 * min(others)
        span = np.ptp(demo.robot_positions, axis=0).max()
        assert np.sqrt(own) < 0.02 * span


def test_default_weights_favour_the_observed_demo(method, demos):
    for j, demo in enumerate(demos):
        k = len(demo) // 2
        observe(method, demo, k)
        weights = np.array(method.predict(demo.robot[k - 1]).info["weights"])
        assert np.argmax(weights) == j


def test_the_answer_moves_with_the_robot_and_ends_near_the_demonstrated_goals(method, demos):
    demo = demos[1]
    observe(method, demo, 60)
    here = method.predict(demo.robot[59]).robot_path
    shifted = demo.robot[59].copy()
    shifted[0::2] += 0.05
    path = method.predict(shifted).robot_path
    assert isinstance(path, TimedPath)
    moved = path.points[0] - here.points[0]
    shift = shifted[0::2] - demo.robot[59][0::2]
    # Towards the robot, never past it: the start's move along the shift is positive and at most the
    # shift, and the start ends closer to the robot. Joints along which the demos hardly vary stay
    # (nearly) put, and the along-path noise couples the joints a little.
    along = moved @ shift / np.linalg.norm(shift)
    assert 0.005 < along <= np.linalg.norm(shift) + 1e-9
    assert np.linalg.norm(path.points[0] - shifted[0::2]) < np.linalg.norm(here.points[0] - shifted[0::2]) - 0.005
    assert np.all(moved >= -1e-3) and np.all(moved <= shift + 1e-9)
    goals = np.array([d.robot_positions[-1] for d in demos])
    assert np.all(path.goal >= goals.min(axis=0) - 0.05) and np.all(path.goal <= goals.max(axis=0) + 0.05)


@pytest.mark.parametrize("speed", [1e8, 1e9, 1e149])
def test_a_robot_moving_implausibly_fast_is_answered_as_if_its_position_along_its_motion_were_unknown(
    method, demos, speed
):
    """The along-path noise's variance swamped the position noise in the sum the conditioning solves:
    at 1e8 the answer lost most of what the robot's position across its motion tells, at 1e9 the sum
    was singular (numpy's LinAlgError). 1e4 is far past any robot's speed: faster, nothing changes."""
    demo = demos[1]
    observe(method, demo, 60)

    def answers(robot_speed: float) -> tuple[np.ndarray, float, float]:
        """The answer, and how far it moves as the robot is moved along and across its motion."""
        state = demo.robot[59].copy()
        state[1::2] = robot_speed  # both joints: along the diagonal

        def answer(shift: list[float]) -> np.ndarray:
            moved = state.copy()
            moved[0::2] += shift
            return method.predict(moved).robot_path.points

        here = answer([0.0, 0.0])
        return here, np.abs(answer([0.05, 0.05]) - here).max(), np.abs(answer([0.05, -0.05]) - here).max()

    here, along, across = answers(speed)
    slower, _, across_slower = answers(1e4)
    np.testing.assert_allclose(here, slower, rtol=0, atol=1e-9)
    assert along < 1e-6 * across and across == pytest.approx(across_slower, rel=1e-6)


@pytest.mark.parametrize("offset", [10.0, -10.0, 1e17])
def test_a_robot_far_outside_the_demonstrations_gets_an_answer_near_their_range(method, demos, offset):
    """The conditioning on the robot's position extrapolates linearly: a robot 1e17 out got an answer
    ending 9e16 out. Now no point lies more than ``REACH`` of the demonstrated range outside it; the
    answer still leans to the robot's side, and the trajectory made of it starts at the robot."""
    demo = demos[1]
    observe(method, demo, 60)
    positions = np.vstack([d.robot_positions for d in demos])
    low, high = positions.min(axis=0), positions.max(axis=0)
    margin = tracking.REACH * (high - low)
    state = demo.robot[59].copy()
    state[0] += offset
    path = method.predict(state).robot_path
    assert np.all(path.points >= low - margin) and np.all(path.points <= high + margin)
    assert path.points[0, 0] > high[0] if offset > 0 else path.points[0, 0] < low[0]
    trajectory = synthesise(path, state[0::2], demo.period, current_velocity=state[1::2])
    np.testing.assert_array_equal(trajectory.positions[0], state[0::2])


def test_the_pace_of_the_person_sets_the_remaining_duration(database, demos):
    """With a weak pace prior (the default is strong: LASA is best served by the demonstrated pace)."""
    method = HDBTrackMethod(TrackingConfig(pace_prior=20.0)).use(database)
    demo = demos[2]
    k = len(demo) // 2
    observe(method, demo, k)
    normal = method.predict(demo.robot[k - 1]).robot_path.duration
    method.reset()
    for state in demo.human[: 2 * k : 2]:  # the same movement at twice the speed
        method.observe(state)
    fast = method.predict(demo.robot[k - 1]).robot_path.duration
    assert fast < 0.75 * normal


def calls_made(function) -> int:
    """Python and C calls ``function`` makes, the garbage collector off meanwhile: a collection inside it
    would count as its calls the finalizers of earlier tests' garbage (an ``NpzFile.__del__`` left in a
    traceback's cycle) or hypothesis's gc callback (4 calls), wherever the allocations before put it."""
    count = 0

    def profile(frame, event, arg):
        nonlocal count
        if event in ("call", "c_call"):
            count += 1

    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    sys.setprofile(profile)
    try:
        function()
    finally:
        sys.setprofile(None)
        if enabled:
            gc.enable()
    return count


def test_cost_per_update_does_not_grow_with_the_observation(method, demos):
    """The same calls early and late, on no more than the live states, which the beams bound well
    below N whatever the history: the cost does not depend on how much has been observed."""
    demo = demos[3]
    method.reset()
    counts, live = {}, []
    for k, state in enumerate(demo.human):
        observe_calls = calls_made(lambda s=state: method.observe(s))
        live.append(method.tracker.active.shape[0])
        if k in (5, len(demo) // 2, len(demo) - 1):
            counts[k] = (observe_calls, calls_made(lambda k=k: method.predict(demo.robot[k])))
    assert len(set(counts.values())) == 1, counts
    assert max(live) < 0.5 * method.db.n_samples


def test_the_ablation_ignores_the_person(database, demos):
    ablation = make_method("hdb_track_no_human").use(database)
    answers = []
    for demo in (demos[0], demos[4]):
        observe(ablation, demo, 50)
        answers.append(ablation.predict(demos[0].robot[49]).robot_path.points)
    np.testing.assert_allclose(answers[0], answers[1])
    weights = np.array(ablation.predict(demos[0].robot[49]).info["weights"])
    np.testing.assert_allclose(weights, 1 / len(demos), atol=0.01)  # priors differ with length only


def test_invalid_configurations_are_refused():
    with pytest.raises(ValueError, match="emission_scale"):
        TrackingConfig(emission_scale=0.0)
    with pytest.raises(ValueError, match="pace_bounds"):
        TrackingConfig(pace_bounds=(1.5, 2.0))
    with pytest.raises(RuntimeError, match="no human state"):
        HDBTrackMethod().use(HDBTrackMethod().fit(_two_demos()).db).predict(np.zeros(4))


@pytest.mark.parametrize(
    "field", ["emission_scale", "start_spread", "sharpness", "pace_prior", "condition_ridge", "phase_uncertainty"]
)
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_a_setting_that_is_not_finite_is_refused(field, value):
    """Before, all but emission_scale=nan were taken, and most failed at fit or predict with an unrelated error
    (IndexError, 'a timed path must be finite', 'attempt to get argmax of an empty sequence')."""
    with pytest.raises(ValueError, match=f"{field} must be finite"):
        TrackingConfig(**{field: value})


@pytest.mark.parametrize(
    "setting",
    [
        {"demo_beam": np.nan},
        {"task_beam": np.nan},
        {"robot_noise_levels": (0.1, np.nan)},
        {"current_noise_levels": (np.inf,)},
    ],
)
def test_a_beam_or_noise_level_that_is_nan_is_refused(setting):
    with pytest.raises(ValueError, match=r"^(beams must be positive|invalid conditioning parameters)"):
        TrackingConfig(**setting)


def _two_demos():
    from test.conftest import synthetic_demos

    return synthetic_demos(n_demos=2)


def dense_forward(db, config, observations):
    """Reference: the alignment HMM's forward recursion over all samples, no pruning."""
    states = db.scaler.transform(db.human)
    demo = db.demo_of_sample()
    lengths = np.diff(db.offsets)
    index = np.arange(db.n_samples) - db.offsets[demo]
    prior = -index / (config.start_spread * lengths[demo])
    prior[prior < -3.0] = -np.inf
    prior = prior - np.array([np.logaddexp.reduce(prior[demo == d]) for d in range(len(lengths))])[demo]
    steps = np.array(config.step_log_probs) - np.logaddexp.reduce(config.step_log_probs)
    belief = None
    for z in db.scaler.transform(observations):
        emission = -0.5 * np.sum((states - z) ** 2, axis=1) / config.emission_scale**2
        if belief is None:
            belief = prior + emission
            continue
        new = np.full_like(belief, -np.inf)
        for shift in range(3):
            moved = np.full_like(belief, -np.inf)
            moved[shift:] = belief[: len(belief) - shift] + steps[shift]
            moved[index < shift] = -np.inf
            new = np.logaddexp(new, moved)
        belief = new + emission
    return np.array([np.logaddexp.reduce(belief[demo == d]) for d in range(len(lengths))]) - belief.max()


def test_with_infinite_beams_the_tracker_is_the_exact_forward_recursion(database, demos):
    config = TrackingConfig(state_beam=np.inf, demo_beam=np.inf, task_beam=np.inf)
    method = HDBTrackMethod(config).use(database)
    observations = demos[2].human[:70] + 0.05
    for state in observations:
        method.observe(state)
    assert method.tracker.active.shape[0] > 0.9 * database.n_samples  # all but the first steps' unreachable
    log_likelihood, _ = method.tracker.demonstration_estimates()
    np.testing.assert_allclose(log_likelihood, dense_forward(database, config, observations), rtol=1e-9, atol=1e-9)


def test_default_beams_keep_the_answer_of_the_exact_recursion(database, demos):
    exact = HDBTrackMethod(TrackingConfig(state_beam=np.inf, demo_beam=np.inf, task_beam=np.inf)).use(database)
    pruned = HDBTrackMethod().use(database)
    for state in demos[1].human[:90]:
        exact.observe(state)
        pruned.observe(state)
    assert pruned.tracker.active.shape[0] < 0.5 * database.n_samples
    a, b = exact.predict(demos[1].robot[89]).robot_path, pruned.predict(demos[1].robot[89]).robot_path
    np.testing.assert_allclose(a.points, b.points, atol=1e-3 * np.ptp(a.points))
    assert a.duration == pytest.approx(b.duration, rel=1e-3)


def test_a_task_that_trails_early_can_still_win():
    """In one database of the ten default pairs, LASA JShape_2:Khamesh demo 5 looks like
    NShape:PShape up to a quarter of its movement (by over 50 nats) and like itself from half of
    it: no task may be pruned for good on early evidence."""
    from hdb_collab.datasets import load_tasks
    from hdb_collab.evaluation.runner import DEFAULT_PAIRS

    demos = load_tasks(list(DEFAULT_PAIRS))
    index = [k for k, demo in enumerate(demos) if demo.task == "JShape_2:Khamesh"][5]
    test = demos[index]
    method = HDBTrackMethod().fit(demos[:index] + demos[index + 1 :])
    quarter, half = len(test) // 4, len(test) // 2
    observe(method, test, quarter)
    assert method.predict(test.robot[quarter - 1]).task == "NShape:PShape"
    for state in test.human[quarter:half]:
        method.observe(state)
    prediction = method.predict(test.robot[half - 1])
    assert prediction.task == "JShape_2:Khamesh" and prediction.task_confidence > 0.99


def _reaches(count: int, seed: int = 3):
    """Demonstrations where the person decides the robot's goal: the hand reaches a point and holds,
    then the robot moves to that point mirrored (a handover in 2-D). ``(demos, robot goals)``."""
    rng = np.random.default_rng(seed)
    t = np.arange(150)
    hand, robot = min_jerk(t / 50.0)[:, None], min_jerk((t - 70) / 60.0)[:, None]
    demos, goals = [], []
    for i in range(count):
        point = rng.uniform([0.3, -0.2], [0.6, 0.2])
        goal = np.array([-point[1], point[0]])
        human = hand * point + rng.normal(scale=1e-3, size=(t.size, 2))
        demos.append(Demonstration.from_positions(f"reach#{i}", human, robot * goal, 0.01, ("x", "y"), ("j1", "j2")))
        goals.append(goal)
    return demos, np.array(goals)


def test_the_persons_current_position_carries_the_goal_where_it_decides_it():
    """The hand has arrived, the robot not yet started: only the person can tell where it must go.

    Left out in turn, each reach is answered from its robot's true (home) state; conditioning on
    the current hand position (its noise chosen by leave-one-out) finds the goal far better than
    the same method without it. (Medians over the folds: a reach beyond all the others' range is
    missed by both, as every answer stays within the demonstrations' range.)
    """
    demos, goals = _reaches(16)
    spread = np.linalg.norm(goals - goals.mean(axis=0), axis=1).mean()
    misses = {}
    for name, config in (("current", TrackingConfig()), ("without", TrackingConfig(current_noise_levels=(1e3,)))):
        misses[name] = []
        for i, demo in enumerate(demos):
            method = HDBTrackMethod(config).fit([d for j, d in enumerate(demos) if j != i])
            observe(method, demo, 65)
            misses[name].append(np.linalg.norm(method.predict(demo.robot[64]).robot_path.goal - goals[i]))
    assert np.median(misses["current"]) < 0.1 * spread
    assert np.median(misses["current"]) < 0.65 * np.median(misses["without"])


def test_the_leave_one_out_trusts_the_current_position_only_where_it_tells_the_robots_answer():
    demos, _ = _reaches(12)
    decided = HDBTrackMethod().fit(demos)
    late = decided._current_noise[0][decided.config.noise_phases // 2 :]
    assert np.all(late <= 0.1 * decided._human_variance)  # strong: the weakest level is 1e3
    # The same reaches, each robot movement given to another person's reach: the hand tells nothing.
    order = np.random.default_rng(0).permutation(len(demos))
    unrelated = [
        Demonstration.from_positions(
            d.name, d.human_positions, demos[k].robot_positions, d.period, d.human_axes, d.joint_names
        )
        for d, k in zip(demos, order, strict=True)
    ]
    ignored = HDBTrackMethod().fit(unrelated)
    weakest = max(ignored.config.current_noise_levels) * ignored._human_variance
    np.testing.assert_allclose(ignored._current_noise[0], weakest)


def test_a_phases_noise_choice_pools_its_neighbours_leave_one_out():
    """One phase's leave-one-out over six demonstrations is noisy; a choice pools its neighbours'.

    Pooled over the whole table every phase gets one level. At the start, where every LASA robot
    demonstration is at the origin and no level can predict anything, one phase alone picks the
    strongest level by chance; pooled with its neighbours it does not.
    """
    demos = load_pair("GShape:JShape")[:6]
    tables = {k: HDBTrackMethod(TrackingConfig(noise_smoothing=k)).fit(demos)._robot_noise[0] for k in (0, 1, 20)}
    strongest = tables[0].min()
    assert np.unique(tables[20]).size == 1
    assert np.unique(tables[0]).size > 1
    assert tables[0][0] == strongest and tables[1][0] > strongest


def _alike_tasks(count: int, seed: int = 5):
    """Two tasks the person performs alike (the very same human movements) while the robot moves
    oppositely: ``(demos, test human, robot movement of "up")``."""
    rng = np.random.default_rng(seed)
    t = np.arange(120)
    hand, robot = min_jerk(t / 60.0)[:, None], min_jerk((t - 20) / 80.0)[:, None]
    noise = rng.normal(scale=1e-3, size=(count + 1, t.size, 2))
    humans = [hand * rng.uniform([0.4, 0.1], [0.6, 0.3]) + noise[i] for i in range(count + 1)]
    robots = [robot * rng.uniform([0.8, 0.2], [1.2, 0.4]) for _ in range(count)]
    demos = [
        Demonstration.from_positions(f"{task}#{i}", human, sign * moves, 0.01, ("x", "y"), ("j1", "j2"), task=task)
        for task, sign in (("up", 1.0), ("down", -1.0))
        for i, (human, moves) in enumerate(zip(humans[:count], robots, strict=True))
    ]
    return demos, humans[count], robot * np.array([1.0, 0.3])


def one_level_at_a_time(conditioning, innovation, noises):
    """``_Conditioning.corrections`` as the leave-one-out computed it before: a correction per level."""
    return np.stack([conditioning.correction(innovation, noise) for noise in noises])


def test_the_leave_one_out_ranks_its_levels_by_batched_corrections_as_one_at_a_time(monkeypatch):
    """All levels of a held-out demonstration in a few calls (fitting 100 demonstrations of one task:
    8 s, then 2.4), to rounding the same corrections, and the same level chosen at every phase."""
    rng = np.random.default_rng(3)
    conditioning = tracking._Conditioning(rng.normal(size=(6, 9)), rng.normal(size=(6, 40)), 0.1)
    noises = np.stack([level * np.eye(9) for level in (1e-3, 0.1, 1.0, 1e3)])
    innovation = rng.normal(size=9)
    np.testing.assert_allclose(
        conditioning.corrections(innovation, noises),
        one_level_at_a_time(conditioning, innovation, noises),
        rtol=1e-10,
        atol=1e-13,
    )
    demos = load_pair("GShape:JShape")[:6]
    batched = HDBTrackMethod().fit(demos)
    monkeypatch.setattr(tracking._Conditioning, "corrections", one_level_at_a_time)
    single = HDBTrackMethod().fit(demos)
    assert np.array_equal(batched._robot_noise, single._robot_noise)
    assert np.array_equal(batched._current_noise, single._current_noise)


def test_under_doubt_between_tasks_the_answer_blends_them_by_their_posterior():
    """Nothing the person does tells "up" from "down": the posterior stays even, and the blend of
    both tasks' answers errs less, over the two possible truths, than committing to either."""
    demos, human, up = _alike_tasks(6)
    test = Demonstration.from_positions("test", human, up, 0.01, ("x", "y"), ("j1", "j2"))
    k = 30
    errors = {}
    for blend in (1, 3):
        method = HDBTrackMethod(TrackingConfig(blend_tasks=blend)).fit(demos)
        observe(method, test, k)
        prediction = method.predict(test.robot[k - 1])
        assert prediction.task_confidence == pytest.approx(0.5)
        assert len(prediction.info["blended_tasks"]) == min(blend, 2)
        trajectory = synthesise(prediction.robot_path, test.robot[k - 1, 0::2], 0.01)
        errors[blend] = [arc_length_mse(trajectory.positions, sign * up[k - 1 :], 100) for sign in (1.0, -1.0)]
    assert np.mean(errors[3]) < 0.6 * np.mean(errors[1])
    assert np.ptp(errors[3]) < 0.1 * np.ptp(errors[1])  # the blend favours neither truth


def test_a_task_the_person_has_ruled_out_is_not_blended():
    """Once the person's movement tells the tasks apart, the answer is the recognised task's alone."""
    demos, human, up = _alike_tasks(6)
    axes, joints = ("x", "y"), ("j1", "j2")
    demos = [d for d in demos if d.task == "up"] + [
        Demonstration.from_positions(d.name, -d.human_positions, d.robot_positions, 0.01, axes, joints, task=d.task)
        for d in demos
        if d.task == "down"
    ]
    test = Demonstration.from_positions("test", human, up, 0.01, ("x", "y"), ("j1", "j2"))
    answers = []
    for blend in (1, 3):
        method = HDBTrackMethod(TrackingConfig(blend_tasks=blend)).fit(demos)
        observe(method, test, 60)
        prediction = method.predict(test.robot[59])
        assert prediction.task == "up" and prediction.info["blended_tasks"] == ["up"]
        answers.append(prediction.robot_path.points)
    np.testing.assert_array_equal(answers[0], answers[1])


@pytest.mark.parametrize("name", ["hdb_track", "hdb_track_no_human"])
def test_a_robot_no_demonstration_moves_is_answered_where_it_holds(demos, name):
    """Its variance is 0, and noise levels scaled by it made the conditioning singular (LinAlgError)."""
    held = [
        Demonstration.from_positions(
            d.name, d.human_positions, np.tile([1.0, 2.0], (len(d), 1)), d.period, d.human_axes, d.joint_names
        )
        for d in demos
    ]
    method = make_method(name).fit(held[:-1])
    observe(method, held[-1], 50)
    np.testing.assert_allclose(method.predict(held[-1].robot[49]).robot_path.points, [[1.0, 2.0]] * 100, rtol=1e-12)


def test_a_person_no_demonstration_moves_tells_nothing(demos):
    """The answer is the ablation's, which ignores the person; before, the conditioning on the person's
    positions (variance 0) was singular (LinAlgError)."""
    still = [
        Demonstration.from_positions(
            d.name, np.tile([1.0, 2.0], (len(d), 1)), d.robot_positions, d.period, d.human_axes, d.joint_names
        )
        for d in demos
    ]
    answers = []
    for name in ("hdb_track", "hdb_track_no_human"):
        method = make_method(name).fit(still[:-1])
        observe(method, still[-1], 50)
        answers.append(method.predict(still[-1].robot[49]).robot_path.points)
    np.testing.assert_allclose(answers[0], answers[1], atol=1e-9)


@given(
    st.lists(st.lists(st.floats(-60.0, 0.0), min_size=1, max_size=5), min_size=1, max_size=30),
)
def test_a_group_log_sum_is_logaddexp_over_each_group_to_rounding(groups):
    """The tracker's runs of log beliefs summed with their maxima taken out: logaddexp.reduceat's values
    at one exp a value and one log a run."""
    values = np.concatenate([np.array(g) for g in groups])
    first = np.cumsum([0] + [len(g) for g in groups[:-1]])
    expected = np.logaddexp.reduceat(values, first)
    np.testing.assert_allclose(_group_log_sum(values, first), expected, rtol=1e-12, atol=1e-12)
    best = np.maximum.reduceat(values, first)
    np.testing.assert_allclose(_group_log_sum(values, first, best), expected, rtol=1e-12, atol=1e-12)
