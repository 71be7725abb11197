"""Between ROS messages and arrays, without importing ROS.

Messages are read by attribute (duck typing), so the same functions serve rclpy messages in the
nodes and rosbags messages read from bags. Writers fill a message given by the caller, with the
point or pose types passed in, so this module never imports a message package.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

AXES = ("x", "y", "z")
NS = 1_000_000_000


class ConversionError(ValueError):
    """A message does not hold what is expected (missing joint, wrong size, not finite)."""


def stamp_ns(stamp: object) -> int:
    """A ``builtin_interfaces/Time`` or ``Duration`` (``sec``, ``nanosec``) in integer nanoseconds."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def split_ns(ns: int) -> tuple[int, int]:
    """Integer nanoseconds as ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    sec, nanosec = divmod(int(ns), NS)
    return int(sec), int(nanosec)


def set_stamp(target: object, ns: int) -> None:
    """Write integer nanoseconds into a ``Time`` or ``Duration`` message in place."""
    target.sec, target.nanosec = split_ns(ns)


def check_axes(axes: Sequence[str]) -> tuple[str, ...]:
    """Human axes must be distinct names among x, y, z (the position fields of a pose)."""
    axes = tuple(axes)
    if not axes or len(set(axes)) != len(axes) or any(axis not in AXES for axis in axes):
        raise ConversionError(f"human axes must be distinct names among {list(AXES)}, got {list(axes)}")
    return axes


def pose_position(pose_stamped: object, axes: Sequence[str]) -> np.ndarray:
    """The position ``(len(axes),)`` of a ``geometry_msgs/PoseStamped`` along ``axes``."""
    position = pose_stamped.pose.position
    return np.array([getattr(position, axis) for axis in axes], dtype=float)


def joint_values(names: Sequence[str], values: Sequence[float], wanted: Sequence[str], field: str) -> np.ndarray:
    """``values`` (one per entry of ``names``) reordered as ``wanted``; raises naming a missing joint."""
    if len(values) != len(names):
        raise ConversionError(f"{field} has {len(values)} values for {len(names)} joint names")
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in wanted if name not in index]
    if missing:
        raise ConversionError(f"joint(s) {missing} missing from {field} (has {list(names)})")
    return np.asarray(values, dtype=float)[[index[name] for name in wanted]]


def joint_state_arrays(joint_state: object, wanted: Sequence[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """Positions ``(J,)`` of ``wanted`` joints from a ``sensor_msgs/JointState``, velocities if it has them."""
    names = list(joint_state.name)
    positions = joint_values(names, joint_state.position, wanted, "JointState.position")
    velocities = None
    if len(joint_state.velocity) == len(names) and len(names) > 0:
        velocities = joint_values(names, joint_state.velocity, wanted, "JointState.velocity")
    return positions, velocities


def durations_ns(times: np.ndarray) -> np.ndarray:
    """Seconds from the start as integer nanoseconds."""
    return np.round(np.asarray(times, dtype=float) * NS).astype(np.int64)


def fill_joint_trajectory(
    message: object,
    point_type: Callable[[], object],
    joint_names: Sequence[str],
    times: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray | None = None,
) -> object:
    """Fill a ``trajectory_msgs/JointTrajectory``: points ``(K, J)`` at ``times`` ``(K,)`` from the start."""
    message.joint_names = list(joint_names)
    points = []
    secs, nanosecs = np.divmod(durations_ns(times), NS)
    rows = velocities.tolist() if velocities is not None else [None] * len(times)
    for sec, nanosec, position, velocity in zip(
        secs.tolist(), nanosecs.tolist(), np.asarray(positions, dtype=float).tolist(), rows, strict=True
    ):
        point = point_type()
        point.positions = position
        if velocity is not None:
            point.velocities = velocity
        point.time_from_start.sec, point.time_from_start.nanosec = sec, nanosec
        points.append(point)
    message.points = points
    return message


def joint_trajectory_arrays(message: object) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray | None]:
    """Joint names, times ``(K,)``, positions ``(K, J)`` and velocities (``None`` if any point has none)."""
    names = list(message.joint_names)
    points = message.points
    if not points:
        raise ConversionError("the trajectory has no points")
    times = np.array([stamp_ns(point.time_from_start) for point in points], dtype=float) / NS
    positions = np.array([list(point.positions) for point in points], dtype=float)
    if positions.shape != (len(points), len(names)):
        raise ConversionError(f"trajectory points do not all have {len(names)} positions")
    velocities = None
    if all(len(point.velocities) == len(names) for point in points):
        velocities = np.array([list(point.velocities) for point in points], dtype=float)
    return names, times, positions, velocities


def path_points(times: np.ndarray, points: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """A timed path as trajectory points: the hold until ``duration`` becomes a last, repeated point."""
    times, points = np.asarray(times, dtype=float), np.asarray(points, dtype=float)
    if duration > times[-1] + 1e-9:
        times = np.append(times, duration)
        points = np.vstack([points, points[-1]])
    return times, points


def fill_path(
    message: object,
    pose_type: Callable[[], object],
    axes: Sequence[str],
    positions: np.ndarray,
) -> object:
    """Fill ``nav_msgs/Path.poses`` with one ``PoseStamped`` per row of ``positions`` ``(P, len(axes))``.

    Each pose carries the path's header; axes not given stay 0 and orientations are the identity.
    """
    poses = []
    for row in np.asarray(positions, dtype=float).tolist():
        pose = pose_type()
        pose.header = message.header
        for axis, value in zip(axes, row, strict=True):
            setattr(pose.pose.position, axis, value)
        pose.pose.orientation.w = 1.0
        poses.append(pose)
    message.poses = poses
    return message
