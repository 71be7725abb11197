"""From a received robot path to the trajectory sent: what is refused as malformed, and planning."""

import numpy as np
import pytest

from hdb_collab.core.trajectory import TimedPath
from hdb_collab.live.controller import JointLimits, implied_speed, limit_trajectory
from hdb_collab.live.follower import TrajectoryFollower
from hdb_collab.live.planning import PathError, plan_from, robot_path, still_ahead
from hdb_collab.live.safety import SafetyConfig, make_safe

JOINTS = ["joint_1", "joint_2"]


def test_a_received_path_starts_at_its_first_point():
    path = robot_path(JOINTS, np.array([0.5, 1.0, 2.5]), np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), 60.0)
    assert path.times.tolist() == [0.0, 0.5, 2.0] and path.duration == 2.0


@pytest.mark.parametrize(
    ("names", "times", "reason"),
    [
        ([], [0.0, 1.0], "the path has no joint names"),
        (["joint_1", "joint_1"], [0.0, 1.0], r"joint names repeat: \['joint_1', 'joint_1'\]"),
        (JOINTS, [0.0, 1e5], "lasts 100000 s, longer than max_path_duration 60 s"),
    ],
)
def test_a_path_without_distinct_joints_or_too_long_is_malformed(names, times, reason):
    with pytest.raises(PathError, match=reason):
        robot_path(names, np.array(times), np.zeros((2, len(names))), 60.0)
    assert robot_path(JOINTS, np.array([0.0, 60.0]), np.zeros((2, 2)), 60.0).duration == 60.0


PATH = TimedPath(np.array([0.0, 1.0, 2.0]), np.array([[0.0, 0.0], [0.5, 0.2], [1.0, 0.4]]), 2.0)
SLOW = SafetyConfig(JointLimits(("*",), (-np.inf,), (np.inf,), (0.5,)))


def test_the_part_of_a_path_still_ahead_starts_where_the_path_is_then():
    ahead = still_ahead(PATH, 0.5)
    assert ahead.times.tolist() == [0.0, 0.5, 1.5] and ahead.duration == 1.5
    assert np.allclose(ahead.points, [[0.25, 0.1], [0.5, 0.2], [1.0, 0.4]])
    over = still_ahead(PATH, 3.0)
    assert over.times.tolist() == [0.0] and over.points.tolist() == [[1.0, 0.4]] and over.duration == 0.0
    assert still_ahead(PATH, 0.0) is PATH and still_ahead(PATH, -0.1) is PATH


def test_time_scaling_keeps_the_start_of_a_trajectory_that_starts_later():
    late = plan_from(PATH, 0.7, JOINTS, np.zeros(2), None, 0.05)
    slowed = limit_trajectory(late, JOINTS, SLOW.limits)
    assert slowed.times[0] == late.times[0] == 0.7 and slowed.duration > late.duration
    assert implied_speed(slowed.times, slowed.positions).max() <= 0.5 * (1 + 1e-6)


@pytest.mark.parametrize("elapsed", [0.0, 0.05, 0.5, 1.9, 3.0])
def test_a_path_answered_late_is_run_as_it_was_checked_from_where_the_robot_is(elapsed):
    """A controller reads time_from_start from the path's stamp: what it runs from the moment it
    takes the trajectory (``elapsed`` s after the stamp) starts at the joints and keeps the limits."""
    current = np.array([0.1, 0.0])
    trajectory = make_safe(plan_from(PATH, elapsed, JOINTS, current, None, 0.05, hold=0.2), JOINTS, current, SLOW)
    assert trajectory.times[0] == elapsed and np.array_equal(trajectory.positions[0], current)
    assert trajectory.times[-1] >= elapsed + 0.2 and np.allclose(trajectory.positions[-1], PATH.goal)
    robot, stamp = TrajectoryFollower(JOINTS, current), 100.0
    times, positions, velocities = trajectory.times, trajectory.positions, trajectory.velocities
    robot.accept(JOINTS, times, positions, velocities, stamp=stamp, now=stamp + elapsed)
    clock = stamp + elapsed + np.arange(0.0, trajectory.duration - elapsed + 0.1, 0.005)
    run = np.array([robot.state(t)[0] for t in clock])
    assert np.allclose(run[0], current)
    assert np.abs(np.diff(run, axis=0)).max() <= 0.5 * 0.005 * (1 + 1e-6)
    assert np.allclose(run[-1], PATH.goal)
