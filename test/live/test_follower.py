import numpy as np
import pytest

from hdb_collab.live.follower import FollowerError, TrajectoryFollower


def test_the_robot_holds_its_start_until_a_trajectory_comes():
    follower = TrajectoryFollower(["a", "b"], [1.0, 2.0])
    positions, velocities = follower.state(5.0)
    np.testing.assert_array_equal(positions, [1.0, 2.0])
    np.testing.assert_array_equal(velocities, [0.0, 0.0])


def test_trajectories_are_followed_from_their_stamp_matched_by_name():
    follower = TrajectoryFollower(["a", "b"], [0.0, 0.0])
    times = np.array([0.0, 1.0, 2.0])
    positions = np.array([[0.0, 0.0], [10.0, 1.0], [20.0, 2.0]])  # order b, a
    velocities = np.array([[10.0, 1.0], [10.0, 1.0], [0.0, 0.0]])
    follower.accept(["b", "a"], times, positions, velocities, stamp=100.0, now=100.5)
    p, v = follower.state(101.5)
    np.testing.assert_allclose(p, [1.5, 15.0])
    np.testing.assert_allclose(v, [0.5, 5.0])
    np.testing.assert_allclose(follower.state(200.0)[0], [2.0, 20.0])
    np.testing.assert_allclose(follower.state(200.0)[1], [0.0, 0.0])


def test_a_new_trajectory_replaces_the_old_one():
    follower = TrajectoryFollower(["a"], [0.0])
    follower.accept(["a"], np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), None, stamp=0.0, now=0.0)
    follower.accept(["a"], np.array([0.0, 1.0]), np.array([[0.5], [-1.0]]), None, stamp=0.5, now=0.5)
    np.testing.assert_allclose(follower.state(1.0)[0], [-0.25])
    assert follower.accepted == 2


def test_before_the_first_point_the_robot_moves_from_where_it_is():
    follower = TrajectoryFollower(["a"], [0.0])
    follower.accept(["a"], np.array([1.0]), np.array([[2.0]]), np.array([[0.0]]), stamp=0.0, now=10.0)
    np.testing.assert_allclose(follower.state(10.5)[0], [1.0])


def test_invalid_trajectories_are_rejected_as_the_controller_would():
    follower = TrajectoryFollower(["a", "b"], [0.0, 0.0])
    times, positions = np.array([0.0, 1.0]), np.zeros((2, 2))
    with pytest.raises(FollowerError, match="not all of"):
        follower.accept(["a"], times, positions[:, :1], None, stamp=0.0, now=0.0)
    with pytest.raises(FollowerError, match="ends in the past"):
        follower.accept(["a", "b"], times, positions, None, stamp=1.0, now=5.0)
    with pytest.raises(FollowerError, match="not zero"):
        follower.accept(["a", "b"], times, positions, np.ones((2, 2)), stamp=0.0, now=0.0)
    assert follower.accepted == 0
    with pytest.raises(ValueError, match="one finite value per joint"):
        TrajectoryFollower(["a", "b"], [0.0])
