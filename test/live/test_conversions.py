from types import SimpleNamespace as NS

import numpy as np
import pytest

from hdb_collab.conversions import (
    ConversionError,
    check_axes,
    fill_joint_trajectory,
    fill_path,
    joint_state_arrays,
    joint_trajectory_arrays,
    path_points,
    pose_position,
    split_ns,
    stamp_ns,
)


def stamp(sec=0, nanosec=0):
    return NS(sec=sec, nanosec=nanosec)


def test_stamps_round_trip_through_integer_nanoseconds():
    assert stamp_ns(stamp(3, 5)) == 3_000_000_005
    assert split_ns(3_000_000_005) == (3, 5)
    assert split_ns(999_999_999) == (0, 999_999_999)


def test_pose_positions_are_read_along_the_axes():
    pose = NS(pose=NS(position=NS(x=1.0, y=2.0, z=3.0)))
    np.testing.assert_array_equal(pose_position(pose, ("y", "x")), [2.0, 1.0])
    with pytest.raises(ConversionError, match="distinct names"):
        check_axes(["x", "w"])
    with pytest.raises(ConversionError):
        check_axes(["x", "x"])


def test_joint_states_are_matched_by_name():
    state = NS(name=["b", "a", "c"], position=[2.0, 1.0, 3.0], velocity=[0.2, 0.1, 0.3])
    positions, velocities = joint_state_arrays(state, ["a", "b"])
    np.testing.assert_array_equal(positions, [1.0, 2.0])
    np.testing.assert_array_equal(velocities, [0.1, 0.2])
    no_velocity = NS(name=["a", "b"], position=[1.0, 2.0], velocity=[])
    assert joint_state_arrays(no_velocity, ["a"])[1] is None
    with pytest.raises(ConversionError, match=r"\['d'\] missing"):
        joint_state_arrays(state, ["a", "d"])
    with pytest.raises(ConversionError, match="2 values for 3"):
        joint_state_arrays(NS(name=["a", "b", "c"], position=[1.0, 2.0], velocity=[]), ["a"])


class Point:
    def __init__(self):
        self.positions, self.velocities = [], []
        self.time_from_start = stamp()


def test_joint_trajectories_round_trip():
    times = np.array([0.0, 0.02, 1.5])
    positions = np.array([[0.0, 1.0], [0.1, 1.1], [0.2, 1.2]])
    velocities = np.array([[1.0, 1.0], [0.5, 0.5], [0.0, 0.0]])
    message = fill_joint_trajectory(NS(), Point, ["j1", "j2"], times, positions, velocities)
    assert message.points[2].time_from_start.sec == 1 and message.points[2].time_from_start.nanosec == 500_000_000
    names, t, p, v = joint_trajectory_arrays(message)
    assert names == ["j1", "j2"]
    np.testing.assert_allclose(t, times)
    np.testing.assert_array_equal(p, positions)
    np.testing.assert_array_equal(v, velocities)
    without = fill_joint_trajectory(NS(), Point, ["j1", "j2"], times, positions)
    assert joint_trajectory_arrays(without)[3] is None
    with pytest.raises(ConversionError, match="no points"):
        joint_trajectory_arrays(NS(joint_names=["j1"], points=[]))


def test_a_path_hold_becomes_a_repeated_last_point():
    times, points = path_points(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), duration=1.5)
    np.testing.assert_array_equal(times, [0.0, 1.0, 1.5])
    np.testing.assert_array_equal(points, [[0.0], [1.0], [1.0]])
    times, _ = path_points(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), duration=1.0)
    assert times.tolist() == [0.0, 1.0]


def test_paths_fill_poses_with_the_header():
    class Pose:
        def __init__(self):
            self.header = None
            self.pose = NS(position=NS(x=0.0, y=0.0, z=0.0), orientation=NS(x=0.0, y=0.0, z=0.0, w=0.0))

    message = fill_path(NS(header="h"), Pose, ("x", "z"), np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert [p.header for p in message.poses] == ["h", "h"]
    assert (message.poses[1].pose.position.x, message.poses[1].pose.position.z) == (3.0, 4.0)
    assert message.poses[0].pose.orientation.w == 1.0
