import sys

import numpy as np
import pytest

from hdb_collab.core import TimedPath, synthesise
from hdb_collab.core.methods import make_method
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.core.tracking import HDBTrackMethod, TrackingConfig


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
    method = HDBTrackMethod(TrackingConfig(sharpness=500.0, emission_scale=0.3)).use(database)
    for j, demo in enumerate(demos):
        k = int(fraction * len(demo))
        observe(method, demo, k)
        prediction = method.predict(demo.robot[k - 1])
        weights = np.array(prediction.info["weights"])
        assert np.argmax(weights) == j and weights[j] > 0.5
        assert abs(prediction.info["indices"][j] - (k - 1)) <= 2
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
    # Towards the robot, never past it; joints along which the demos never vary stay put (noise).
    assert np.all(moved >= -1e-9) and np.all(moved <= 0.05 + 1e-9) and moved.max() > 0.01
    goals = np.array([d.robot_positions[-1] for d in demos])
    assert np.all(path.goal >= goals.min(axis=0) - 0.05) and np.all(path.goal <= goals.max(axis=0) + 0.05)


def test_the_pace_of_the_person_sets_the_remaining_duration(method, demos):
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
    count = 0

    def profile(frame, event, arg):
        nonlocal count
        if event in ("call", "c_call"):
            count += 1

    sys.setprofile(profile)
    try:
        function()
    finally:
        sys.setprofile(None)
    return count


def test_cost_per_update_does_not_grow_with_the_observation(method, demos):
    """Same calls on the same fixed-size arrays early and late: the cost is O(N), not O(history)."""
    demo = demos[3]
    method.reset()
    counts = {}
    for k, state in enumerate(demo.human):
        observe_calls = calls_made(lambda s=state: method.observe(s))
        assert method.tracker.log_belief.shape == (method.db.n_samples,)
        if k in (5, len(demo) // 2, len(demo) - 1):
            counts[k] = (observe_calls, calls_made(lambda k=k: method.predict(demo.robot[k])))
    assert len(set(counts.values())) == 1, counts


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


def _two_demos():
    from test.conftest import synthetic_demos

    return synthetic_demos(n_demos=2)
