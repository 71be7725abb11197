import numpy as np
import pytest

from hdb_collab.core.trajectory import Trajectory
from hdb_collab.live.controller import JointLimits, check_joint_trajectory, limit_trajectory


def valid():
    times = np.array([0.0, 0.1, 0.2])
    positions = np.array([[0.0, 0.0], [0.1, 0.2], [0.2, 0.4]])
    velocities = np.array([[1.0, 2.0], [1.0, 2.0], [0.0, 0.0]])
    return ["a", "b"], times, positions, velocities


def test_a_valid_trajectory_has_no_problems():
    assert check_joint_trajectory(*valid(), controller_joints=["a", "b", "c"], stamp=10.0, now=10.1) == []


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (lambda n, t, p, v: ([], t, p, v), "empty joint names"),
        (lambda n, t, p, v: (["a", "a"], t, p, v), "repeated"),
        (lambda n, t, p, v: (n, np.array([0.0, 0.1, 0.1]), p, v), "strictly increasing between points 1 and 2"),
        (lambda n, t, p, v: (n, np.array([0.0, 0.1, np.inf]), p, v), "time_from_start contain NaN or infinite"),
        (lambda n, t, p, v: (n, t, p[:, :1], v), "positions have shape"),
        (lambda n, t, p, v: (n, t, np.where(p == 0.2, np.nan, p), v), "positions contain NaN"),
        (lambda n, t, p, v: (n, t, p, v + 1.0), "last point is not zero"),
        (lambda n, t, p, v: (["a", "x"], t, p, v), "not the controller's joints"),
    ],
)
def test_each_rejection_reason_is_named(change, problem):
    problems = check_joint_trajectory(*change(*valid()), controller_joints=["a", "b"])
    assert any(problem in p for p in problems), problems


def test_a_trajectory_ending_in_the_past_is_rejected_unless_stamped_zero():
    assert any("ends in the past" in p for p in check_joint_trajectory(*valid(), stamp=10.0, now=10.5))
    assert check_joint_trajectory(*valid(), stamp=0.0, now=10.5) == []


def test_limits_slow_down_and_clip():
    times = np.linspace(0.0, 1.0, 11)
    positions = np.stack([2 * times, -times], axis=1)
    velocities = np.tile([2.0, -1.0], (11, 1))
    trajectory = Trajectory(times, positions, velocities, np.zeros_like(positions))
    limits = JointLimits(("*", "b"), (-np.inf, -0.5), (1.5, np.inf), (1.0, np.inf))
    limited = limit_trajectory(trajectory, ["a", "b"], limits)
    assert limited.times[-1] == pytest.approx(2.0)  # a's speed 2 over its limit 1
    assert np.max(np.abs(limited.velocities[:, 0])) <= 1.0 + 1e-12
    assert limited.positions[:, 0].max() == 1.5 and limited.positions[:, 1].min() == -0.5
    assert limited.velocities[-1, 0] == 0.0  # held at the bound
    unlimited = limit_trajectory(trajectory, ["a", "b"], JointLimits())
    np.testing.assert_array_equal(unlimited.positions, positions)


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="position_min has 1 values for 2"):
        JointLimits(("a", "b"), (0.0,), (1.0, 1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="must not exceed"):
        JointLimits(("a",), (2.0,), (1.0,), (1.0,))
    with pytest.raises(ValueError, match="positive"):
        JointLimits(("a",), (0.0,), (1.0,), (0.0,))


def test_limits_say_which_joints_they_bound_and_leave_an_unbounded_trajectory_as_it_is():
    limits = JointLimits(("a", "*"), (-1.0, -np.inf), (1.0, np.inf), (np.inf, 2.0))
    assert limits.bounds_positions(["a"]) and not limits.bounds_speed(["a"])
    assert limits.bounds_speed(["b"]) and not limits.bounds_positions(["b"])
    low, high, speed = limits.for_joints(["b", "a"])
    np.testing.assert_array_equal(np.stack([low, high, speed]), [[-np.inf, -1.0], [np.inf, 1.0], [2.0, np.inf]])
    assert limits.for_joints(("b", "a"))[0] is low and not low.flags.writeable  # made once, shared read-only
    fast = Trajectory(np.array([0.0, 0.1]), np.array([[0.0], [100.0]]), np.array([[0.0], [0.0]]), np.zeros((2, 1)))
    assert limit_trajectory(fast, ["c"], JointLimits()) is fast  # nothing to slow down or clip
    assert limit_trajectory(fast, ["b"], limits).times[-1] > 0.1  # a finite speed limit slows it down


def test_point_fields_a_decoder_drops_are_rejected_as_the_controller_rejects_them():
    names, times, positions, velocities = valid()
    counts = np.tile([len(names), len(names), 0, 0], (len(times), 1))
    assert check_joint_trajectory(names, times, positions, velocities, field_lengths=counts) == []
    counts[1, 1] = 1
    counts[2, 2] = len(names) + 1
    counts[0, 3] = len(names)
    assert check_joint_trajectory(names, times, positions, velocities, field_lengths=counts) == [
        f"point 1 has 1 velocities for {len(names)} joints",
        f"point 2 has {len(names) + 1} accelerations for {len(names)} joints",
        "point 0 has effort, which is not supported",
    ]


def test_a_time_beyond_a_messages_range_is_rejected():
    """Time scaled past 2^31 s (a Duration's int32 seconds) was encoded garbled."""
    names, times, positions, velocities = valid()
    assert check_joint_trajectory(names, times * 1e11, positions, velocities) == [
        "time_from_start 2e+10 s beyond a message's range (2^31 s)"
    ]
