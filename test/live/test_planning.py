"""From a received robot path to the trajectory sent: what is refused as malformed, and planning."""

import numpy as np
import pytest

from hdb_collab.live.planning import PathError, robot_path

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
