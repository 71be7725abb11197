import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hdb_collab.core.demonstrations import Demonstration, DemonstrationError, state_vectors
from hdb_collab.core.dmp import DMP, DMPConfig
from hdb_collab.core.interaction_primitives import (
    InteractionPrimitives,
    IPConfig,
    IPMixture,
    dtw_costs,
    position_responses,
)
from hdb_collab.core.methods import make_method
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.core.synthesis import synthesise
from hdb_collab.datasets import load_pair
from test.conftest import synthetic_demos


@pytest.fixture(scope="module")
def lasa():
    demos = load_pair("GShape:JShape")
    return demos[:6], demos[6]


def naive_dtw(observed, reference, low, high):
    """Textbook open-end DTW with a double loop: the reference for the vectorised one."""
    k, m = observed.shape[0], reference.shape[0]
    d = np.full((k, m), np.inf)
    for i in range(k):
        for j in range(int(low[i]), int(high[i]) + 1):
            c = np.sum((observed[i] - reference[j]) ** 2)
            if i == 0:
                best = 0.0 if j == 0 else d[0, j - 1]
            else:
                best = min(d[i - 1, j], d[i - 1, j - 1] if j > 0 else np.inf, d[i, j - 1] if j > 0 else np.inf)
            d[i, j] = c + best
    return d[-1]


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 8), st.integers(2, 9), st.integers(0, 2**32 - 1))
def test_vectorised_dtw_equals_the_textbook_recursion(k, m, seed):
    rng = np.random.default_rng(seed)
    observed, reference = rng.normal(size=(k, 2)), rng.normal(size=(m, 2))
    low = np.sort(rng.integers(0, m, size=k))
    low[0] = 0
    high = np.maximum(low, np.sort(rng.integers(0, m, size=k)))
    np.testing.assert_allclose(dtw_costs(observed, reference, low, high), naive_dtw(observed, reference, low, high))


def test_position_responses_reproduce_a_rollout():
    config = DMPConfig(n_basis=12)
    rng = np.random.default_rng(3)
    dmp = DMP(config, weights=rng.normal(scale=50, size=(12, 1)), goal=np.array([2.0]), tau=3.0)
    rollout = dmp.rollout(np.array([0.5]), 3.0 / 499)
    theta = np.concatenate([dmp.weights[:, 0], dmp.goal, [0.5]])
    np.testing.assert_allclose(position_responses(config, 500) @ theta, rollout.positions[:500, 0], atol=1e-9)


def test_conditioned_on_a_whole_training_demo_it_reproduces_that_robot_movement(lasa):
    """Against the demo's own DMP (what the model holds of it): demo 5 starts with a jump no DMP follows."""
    training, _ = lasa
    ip = InteractionPrimitives(IPConfig(ridge=1e-3, observation_noise=0.01)).fit(training)
    conditioned, unconditioned = [], []
    for demo in training:
        start, duration = demo.robot_positions[0], demo.duration
        own = DMP.fit(demo.robot_positions, demo.period, ip.dmp_config).rollout(start, demo.period).positions
        for state in demo.human:
            ip.observe(state)
        rollout = ip.robot_dmp(ip.condition(duration), duration).rollout(start, demo.period).positions
        prior = ip.robot_dmp(ip.mean, duration).rollout(start, demo.period).positions
        conditioned.append(arc_length_mse(rollout, own))
        unconditioned.append(arc_length_mse(prior, own))
        ip.reset()
    assert max(conditioned) < 0.3, conditioned
    assert np.mean(conditioned) < 0.05 * np.mean(unconditioned), (conditioned, unconditioned)


def test_the_phase_of_a_training_demo_prefix_is_found(lasa):
    training, _ = lasa
    ip = InteractionPrimitives().fit(training)
    demo = training[4]
    for k, state in enumerate(demo.human):
        ip.observe(state)
        if k in (500, 800):
            phase, duration = ip.phase()
            assert phase == pytest.approx(k / (len(demo) - 1), abs=0.05)
            assert duration == pytest.approx(demo.duration, rel=0.1)


def test_predictions_start_at_the_robot_and_end_near_the_true_goal(lasa):
    training, test = lasa
    ip = make_method("ip").fit(training)
    with pytest.raises(RuntimeError, match="no human state"):
        ip.predict(test.robot[0])
    k = len(test) // 2
    for state in test.human[: k + 1]:
        ip.observe(state)
    prediction = ip.predict(test.robot[k])
    path = prediction.robot_path
    assert path.times[0] == 0.0
    np.testing.assert_allclose(path.points[0], test.robot_positions[k])
    span = np.ptp(test.robot_positions, axis=0).max()
    assert np.linalg.norm(path.goal - test.robot_positions[-1]) < 0.2 * span
    assert prediction.human_path.shape[1] == 2
    with pytest.raises(ValueError, match="robot state has shape"):
        ip.predict(test.robot[k, :2])


@settings(max_examples=25, deadline=None)
@given(st.integers(3, 400), st.sampled_from([0.0, 0.2]), st.integers(0, 2**32 - 1))
@example(3, 0.0, 2)  # per-dimension jitters inverted plainly: a covariance numpy's Cholesky refused
def test_the_phase_is_found_on_short_demonstrations_too(length, margin, seed):
    """Fewer samples than DTW reference points: the warp still exists, the phase is in (0, 1]."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, length)
    demos = [
        Demonstration(
            f"d{i}",
            state_vectors(np.column_stack([np.sin(3 * t) + rng.normal(0, 0.05), t**2]), 0.01),
            state_vectors(np.column_stack([t, np.cos(2 * t) * rng.uniform(0.9, 1.1)]), 0.01),
            0.01,
            ("x", "y"),
            ("a", "b"),
        )
        for i in range(4)
    ]
    ip = InteractionPrimitives(IPConfig(duration_margin=margin)).fit(demos[:3])
    for k, state in enumerate(demos[3].human):
        ip.observe(state)
        if k:
            phase, duration = ip.phase()
            assert 0.0 < phase <= 1.0 and np.isfinite(duration)
    assert np.all(np.isfinite(ip.predict(demos[3].robot[-1]).robot_path.points))


def test_a_demonstration_too_short_for_a_dmp_is_named():
    two, other = (
        Demonstration(name, np.zeros((2, 4)), np.zeros((2, 4)), 0.01, ("x", "y"), ("a", "b")) for name in "ab"
    )
    with pytest.raises(DemonstrationError, match="'a'.*needs 3 samples, got 2"):
        InteractionPrimitives().fit([two, other])


def test_misuse_is_named(lasa):
    training, test = lasa
    with pytest.raises(RuntimeError, match="not fitted"):
        InteractionPrimitives().observe(test.human[0])
    ip = InteractionPrimitives().fit(training)
    with pytest.raises(ValueError, match="NaN"):
        ip.observe(np.full(4, np.nan))
    with pytest.raises(ValueError, match="human state has shape"):
        ip.observe(test.human[0, :2])


def test_invalid_configurations_are_named():
    with pytest.raises(ValueError, match="observation_noise"):
        IPConfig(observation_noise=0.0)
    with pytest.raises(ValueError, match="duration_margin"):
        IPConfig(duration_margin=1.5)


@pytest.mark.parametrize("copies", [1, 2])
def test_one_demonstration_or_identical_ones_are_answered_with_that_demonstration(copies):
    """Their parameters vary in nothing; the covariance's jitter, floored at 1e-300 of a zero variance,
    made the precision inf and every answer NaN ("a timed path must be finite")."""
    demo = synthetic_demos()[2]
    training = [
        Demonstration(f"copy{i}", demo.human, demo.robot, demo.period, demo.human_axes, demo.joint_names)
        for i in range(copies)
    ]
    k = len(demo) // 2
    for method in (InteractionPrimitives(), IPMixture())[:copies]:  # the mixture needs two per task
        method.fit(training)
        for state in demo.human[:k]:
            method.observe(state)
        trajectory = synthesise(method.predict(demo.robot[k - 1]).robot_path, demo.robot_positions[k - 1], demo.period)
        span = np.ptp(demo.robot_positions, axis=0).max()
        assert np.sqrt(arc_length_mse(trajectory.positions, demo.robot_positions[k - 1 :])) < 0.01 * span


def test_the_answer_does_not_depend_on_the_units_of_any_one_dimension(lasa):
    """One jitter for every parameter, from their mean variance, made the answer depend on units: the
    reversed LASA demonstrations all start at the origin, so the start positions vary in nothing and
    the jitter set their precision; a robot in degrees moved the path by up to 5 % of its span."""
    training, left_out = lasa
    k = len(left_out) // 2

    def answer(human_units, robot_units):
        def scaled(demo):
            human, robot = demo.human * np.repeat(human_units, 2), demo.robot * np.repeat(robot_units, 2)
            return Demonstration(demo.name, human, robot, demo.period, demo.human_axes, demo.joint_names)

        ip = InteractionPrimitives().fit([scaled(demo) for demo in training])
        for state in scaled(left_out).human[:k]:
            ip.observe(state)
        return ip.predict(scaled(left_out).robot[k - 1]).robot_path.points / robot_units

    plain = answer(np.ones(2), np.ones(2))
    span = np.ptp(plain, axis=0).max()
    units = (([1.0, 1.0], [57.3, 57.3]), ([1.0, 1.0], [1.0, 1000.0]), ([0.001, 1.0], [1.0, 1.0]))  # (human, robot)
    for human_units, robot_units in units:
        rescaled = answer(np.array(human_units), np.array(robot_units))
        assert rescaled.shape == plain.shape
        np.testing.assert_allclose(rescaled, plain, rtol=0, atol=1e-9 * span)
