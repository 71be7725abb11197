"""UR5 kinematics: known poses, the Jacobian against finite differences, IK tracking a tool path."""

import numpy as np
import pytest

from hdb_collab.datasets.ur5 import UR5, IKError, pose_error, track_path, yaw_transform


def test_zero_joints_give_the_ur5_s_stretched_pose():
    # All joints at zero: the arm stretched along the base's -x, a2 + a3 out, d4 + d6 aside, d1 - d5 up.
    np.testing.assert_allclose(UR5().tool_position(np.zeros(6)), [-0.81725, -0.19145, 0.089159 - 0.09465], atol=1e-12)


def test_the_base_transform_places_the_arm_in_the_world():
    q = np.array([0.3, -1.2, 1.0, -0.4, 1.3, 0.2])
    base = yaw_transform((0.1, -0.2, 0.3), np.pi)
    moved = UR5(base=base).tool(q)
    np.testing.assert_allclose(moved, base @ UR5().tool(q), atol=1e-12)


def test_the_jacobian_matches_finite_differences():
    robot = UR5(base=yaw_transform((0.0, 0.0, 0.0), np.pi))
    q = np.random.default_rng(1).uniform(-2, 2, size=(4, 6))
    jacobian, tool = robot.jacobian(q)
    step = 1e-6
    for i in range(6):
        dq = step * np.eye(6)[i]
        delta = pose_error(robot.tool(q + dq), robot.tool(q - dq)) / (2 * step)
        np.testing.assert_allclose(jacobian[..., i], delta, atol=1e-6)
    np.testing.assert_allclose(tool, robot.tool(q), atol=1e-12)


def test_pose_error_is_the_rotation_vector_between_orientations():
    target = yaw_transform((0.0, 0.0, 0.0), 0.7)
    np.testing.assert_allclose(pose_error(target, np.eye(4)), [0, 0, 0, 0, 0, 0.7], atol=1e-12)
    np.testing.assert_allclose(pose_error(np.eye(4), np.eye(4)), np.zeros(6), atol=1e-12)


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """The homogeneous transform rotating by ``angle`` about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    transform = np.eye(4)
    transform[:3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    return transform


@pytest.mark.parametrize("angle", [1e-12, 1e-6, 0.3, np.pi / 2, 2.0, 3.0, np.pi - 1e-6, np.pi - 1e-10, np.pi])
def test_pose_error_reads_every_angle_up_to_a_half_turn(angle):
    """Near 180 degrees the skew part of the rotation vanishes; a half turn was read as no error at all."""
    axes = np.random.default_rng(3).normal(size=(20, 3))
    for axis in axes / np.linalg.norm(axes, axis=1, keepdims=True):
        current = rotation_about(np.array([0.6, 0.0, 0.8]), 0.4)
        target = rotation_about(axis, angle) @ current
        error = pose_error(target, current)[3:]
        if angle == np.pi:  # a half turn about axis is one about -axis too
            error *= np.sign(error @ axis)
        np.testing.assert_allclose(error, angle * axis, atol=1e-7)
    stacked = np.stack([rotation_about(a, angle) for a in axes / np.linalg.norm(axes, axis=1, keepdims=True)])
    np.testing.assert_allclose(np.linalg.norm(pose_error(stacked, np.eye(4))[:, 3:], axis=1), angle, atol=1e-7)


def test_ik_tracks_a_tool_path_continuously():
    robot = UR5()
    q0 = np.array([0.0, -2.0, 1.9, 0.1, np.pi / 2, 0.0])
    path_q = q0 + np.linspace(0, 1, 60)[:, None] * np.array([0.4, 0.5, -0.6, 0.2, -0.3, 0.5])
    poses = robot.tool(path_q)[None]  # a reachable path: the tool poses of a joint path
    solved = track_path(robot, poses, q0[None])[0]
    np.testing.assert_allclose(solved, path_q, atol=1e-5)  # the same branch, seeded point to point
    np.testing.assert_allclose(robot.tool(solved), poses[0], atol=1e-6)


def test_ik_reports_an_unreachable_point():
    robot = UR5()
    q0 = np.array([0.0, -2.0, 1.9, 0.1, np.pi / 2, 0.0])
    poses = np.broadcast_to(robot.tool(q0), (1, 2, 4, 4)).copy()
    poses[0, 1, :3, 3] += [2.0, 0.0, 0.0]  # two metres away
    with pytest.raises(IKError, match="point 1"):
        track_path(robot, poses, q0[None])
