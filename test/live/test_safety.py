"""What make_safe lets through is safe (checked independently); clamp never refuses a start inside the limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core.trajectory import TimedPath, Trajectory
from hdb_collab.live.controller import JointLimits, limit_trajectory
from hdb_collab.live.planning import held_until, plan_trajectory
from hdb_collab.live.safety import (
    SafetyConfig,
    UnsafeStart,
    UnsafeTrajectory,
    make_safe,
    safety_problems,
    start_state,
    unlimited_speeds,
)

NAMES = ["joint_1", "joint_2"]
finite = st.floats(-50, 50, allow_nan=False)


@st.composite
def cases(draw):
    n = draw(st.integers(1, 6))
    points = np.array(draw(st.lists(st.tuples(finite, finite), min_size=n, max_size=n)))
    steps = draw(st.lists(st.floats(0.01, 1.0), min_size=n - 1, max_size=n - 1))
    times = np.concatenate([[0.0], np.cumsum(steps)])
    path = TimedPath(times, points, duration=float(times[-1] + draw(st.floats(0.0, 0.5))))
    low = np.array(draw(st.tuples(st.floats(-60, 0), st.floats(-60, 0))))
    high = low + np.array(draw(st.tuples(st.floats(1, 100), st.floats(1, 100))))
    speed = np.array(draw(st.tuples(st.floats(0.5, 200), st.floats(0.5, 200))))
    inside = draw(st.booleans())
    if inside:
        current = low + (high - low) * np.array(draw(st.tuples(st.floats(0, 1), st.floats(0, 1))))
    else:
        current = np.array(draw(st.tuples(finite, finite)))
    velocity = np.array(draw(st.tuples(st.floats(-20, 20), st.floats(-20, 20))))
    limits = JointLimits(tuple(NAMES), tuple(low), tuple(high), tuple(speed))
    mode = draw(st.sampled_from(["clamp", "refuse"]))
    return path, current, velocity, SafetyConfig(limits, mode, max_start_step=0.1), inside


def assert_safe(trajectory: Trajectory, current: np.ndarray, config: SafetyConfig) -> None:
    low, high, speed = config.limits.for_joints(NAMES)
    t, p, v = trajectory.times, trajectory.positions, trajectory.velocities
    assert np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and np.all(np.isfinite(v))
    assert np.all(np.diff(t) > 0)
    assert np.all(v[-1] == 0.0)
    assert np.all(p >= low - 1e-9) and np.all(p <= high + 1e-9)
    assert np.all(np.abs(v) <= speed * (1 + 1e-6))
    assert np.all(np.abs(np.diff(p, axis=0)) / np.diff(t)[:, None] <= speed * (1 + 1e-6) + 1e-6)
    assert np.all(np.abs(p[0] - current) <= config.max_start_step)


@settings(max_examples=300, deadline=None)
@given(cases())
def test_what_make_safe_returns_is_safe(case):
    path, current, velocity, config, inside = case
    trajectory = plan_trajectory(path, NAMES, current, velocity, 0.05)
    try:
        safe = make_safe(trajectory, NAMES, current, config)
    except UnsafeTrajectory as error:
        assert str(error).startswith("trajectory refused: ")
        assert not (config.mode == "clamp" and inside), f"clamp refused a start inside the limits: {error}"
        return
    assert_safe(safe, current, config)


def test_each_kind_of_unsafe_trajectory_is_named():
    config = SafetyConfig(JointLimits(("*",), (-1.0,), (1.0,), (2.0,)), "refuse", max_start_step=0.1)
    times = np.array([0.0, 0.5, 1.0])
    ok = np.array([[0.0, 0.0], [0.5, 0.5], [0.6, 0.6]])
    zero = np.zeros((3, 2))
    assert safety_problems(NAMES, times, ok, zero, ok[0], config) == []
    cases = {
        "NaN": (times, np.where(ok == 0.5, np.nan, ok), zero, ok[0]),
        "not strictly increasing": (np.array([0.0, 0.5, 0.5]), ok, zero, ok[0]),
        "last point is not zero": (times, ok, np.ones((3, 2)) * 0.1, ok[0]),
        "outside [-1, 1]": (times, ok * 3, zero, ok[0] * 3),
        "over its limit": (np.array([0.0, 0.1, 1.0]), ok, zero, ok[0]),
        "jumps": (times, ok, zero, ok[0] + 0.5),
    }
    for reason, (t, p, v, current) in cases.items():
        problems = safety_problems(NAMES, t, p, v, current, config)
        assert any(reason in problem for problem in problems), (reason, problems)


def test_clamp_slows_a_fast_trajectory_down_and_refuse_refuses_it():
    path = TimedPath(np.array([0.0, 0.2]), np.array([[0.0, 0.0], [2.0, -2.0]]), duration=0.3)
    trajectory = plan_trajectory(path, NAMES, np.zeros(2), None, 0.05)
    limits = JointLimits(("*",), (-5.0,), (5.0,), (1.0,))
    safe = make_safe(trajectory, NAMES, np.zeros(2), SafetyConfig(limits, "clamp"))
    assert safe.duration > trajectory.duration * 2
    with pytest.raises(UnsafeTrajectory, match="speed .* over its limit 1"):
        make_safe(trajectory, NAMES, np.zeros(2), SafetyConfig(limits, "refuse"))


def test_invalid_safety_settings_are_refused():
    with pytest.raises(ValueError, match="limit_mode"):
        SafetyConfig(mode="ignore")
    with pytest.raises(ValueError, match="max_start_step"):
        SafetyConfig(max_start_step=0.0)
    with pytest.raises(ValueError, match="position_min has 1 values for 2"):
        JointLimits(("a", "b"), (0.0,), (1.0, 1.0), (1.0, 1.0))


@settings(max_examples=100, deadline=None)
@given(cases(), st.floats(0.0, 5.0))
def test_a_trajectory_held_until_later_ends_then_at_rest_on_its_goal_and_stays_safe(case, end):
    path, current, velocity, config, inside = case
    trajectory = plan_trajectory(path, NAMES, current, velocity, 0.05)
    held = held_until(trajectory, end)
    assert held.times[-1] == max(end, trajectory.times[-1])
    np.testing.assert_array_equal(held.positions[-1], trajectory.positions[-1])
    assert np.all(held.velocities[-1] == 0.0) and np.all(held.accelerations[-1] == 0.0)
    np.testing.assert_array_equal(held.positions[: len(trajectory.times)], trajectory.positions)
    try:
        safe = make_safe(held, NAMES, current, config)
    except UnsafeTrajectory as error:
        assert not (config.mode == "clamp" and inside), f"clamp refused a held start inside the limits: {error}"
        return
    assert_safe(safe, current, config)
    assert safe.times[-1] >= held.times[-1]  # time scaling only ever ends later


FAST = JointLimits(tuple(NAMES), (-10.0, -10.0), (10.0, 10.0), (5.0, 5.0))


def test_a_measured_velocity_over_its_limit_is_clipped_or_refused():
    """Moved on at a 50 rad/s spike for 0.1 s, the trajectory started 5 rad from the joints."""
    measured = np.array([0.0, 1.0])
    start, velocity, clipped = start_state(NAMES, measured, np.array([50.0, -1.0]), 0.1, SafetyConfig(FAST))
    np.testing.assert_allclose(start, [0.5, 0.9], rtol=0, atol=1e-15)
    assert velocity.tolist() == [5.0, -1.0] and clipped == "joint_1 velocity 50 over its limit 5"
    with pytest.raises(UnsafeStart, match=r"^joint_1 velocity 50 over its limit 5 \(limit_mode refuse\)$"):
        start_state(NAMES, measured, np.array([50.0, -1.0]), 0.1, SafetyConfig(FAST, "refuse"))
    within = np.array([4.0, -5.0])  # as before: moved on at the velocity measured
    for mode in ("clamp", "refuse"):
        start, velocity, clipped = start_state(NAMES, measured, within, 0.1, SafetyConfig(FAST, mode))
        assert np.array_equal(start, measured + within * 0.1) and velocity is within and clipped == ""
    assert start_state(NAMES, measured, None, 0.1, SafetyConfig(FAST))[:2] == (measured, None)
    assert start_state(NAMES, measured, np.array([np.nan, 0.0]), 0.1, SafetyConfig(FAST))[1] is None


def test_without_a_speed_limit_a_velocity_spike_moves_the_whole_trajectory_and_a_limit_bounds_it():
    """The figures ``unlimited_speeds`` and the synthesiser's start-up warning quote: a 50 rad/s
    spike measured 5 ms before the stamp, on a path to 1 rad."""
    path = TimedPath(np.linspace(0.0, 3.0, 30), np.column_stack([np.linspace(0.0, 1.0, 30), np.zeros(30)]), 3.0)
    measured, spike = np.zeros(2), np.array([50.0, 0.0])
    reached = {}
    for limits in (JointLimits(), FAST):
        config = SafetyConfig(limits)
        start, moving, _ = start_state(NAMES, measured, spike, 0.005, config)
        trajectory = make_safe(plan_trajectory(path, NAMES, start, moving, 0.05), NAMES, start, config)
        planned = np.interp(trajectory.times, path.times, path.points[:, 0])
        reached[limits.max_velocity] = (
            start[0],
            trajectory.positions[:, 0].max(),
            np.abs(trajectory.positions[:, 0] - planned).max(),
        )
    (start, top, off), (limited_start, limited_top, limited_off) = reached[(np.inf,)], reached[FAST.max_velocity]
    assert start == pytest.approx(0.25) and top > 4.5 and off > 4.5  # the start 2.5 x max_start_step away
    assert limited_start == pytest.approx(0.025) and limited_top == pytest.approx(1.0) and limited_off < 0.5
    assert unlimited_speeds(JointLimits()) == ["*"] and unlimited_speeds(FAST) == []
    assert unlimited_speeds(JointLimits(("joint_1", "*"), (0.0, 0.0), (1.0, 1.0), (2.0, np.inf))) == ["*"]


@pytest.mark.parametrize(
    ("positions", "velocities", "reason"),
    [
        ([1e200, 0.0], [0.0, 0.0], r"joint_1 position 1e\+200 is beyond ±1e\+09"),
        ([0.0, 0.0], [0.0, -1e160], r"joint_2 velocity -1e\+160 is beyond ±1e\+09"),
    ],
)
def test_a_joint_state_beyond_any_joints_is_no_start(positions, velocities, reason):
    """Finite, but squared in time scaling it overflowed a float (limit_mode clamp too)."""
    for mode in ("clamp", "refuse"):
        with pytest.raises(UnsafeStart, match=reason):
            start_state(NAMES, np.array(positions), np.array(velocities), 0.1, SafetyConfig(FAST, mode))


@settings(max_examples=300, deadline=None)
@given(cases(), st.floats(1.0, 100.0), st.floats(-0.1, 0.1))
def test_a_trajectory_starts_no_further_from_the_joints_measured_than_the_limits_allow(case, spike, ahead):
    """``max_start_step`` from where the joints are moved on to, at most the speed limit for ``ahead`` s."""
    path, measured, velocity, config, inside = case
    try:
        start, moving, _ = start_state(NAMES, measured, velocity * spike, ahead, config)
        safe = make_safe(plan_trajectory(path, NAMES, start, moving, 0.05), NAMES, start, config)
    except (UnsafeStart, UnsafeTrajectory):
        return
    speed = config.limits.for_joints(NAMES)[2]
    reach = config.max_start_step + speed * abs(ahead) * (1 + 1e-6) + 1e-9
    assert np.all(np.abs(safe.positions[0] - measured) <= reach)


def test_a_speed_too_large_to_scale_is_refused_not_an_overflow():
    """Time scaling squared the factor as a Python float: over 1.3e154 that raised OverflowError."""
    times, positions = np.array([0.0, 1.0]), np.array([[0.0, 0.0], [1.0, 0.0]])
    fast = np.array([[1e160, 0.0], [0.0, 0.0]])
    slowed = limit_trajectory(Trajectory(times, positions, fast, np.ones((2, 2))), NAMES, FAST)
    assert np.abs(slowed.velocities).max() <= 5.0 and np.all(slowed.accelerations == 0.0)
    crawl = SafetyConfig(JointLimits(("*",), (-np.inf,), (np.inf,), (1e-200,)))
    with pytest.raises(UnsafeTrajectory, match="time_from_start contain NaN or infinite values"):
        make_safe(Trajectory(times, positions, fast * 1e140, np.ones((2, 2))), NAMES, np.zeros(2), crawl)
