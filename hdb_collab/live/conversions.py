"""Between ROS messages and arrays, without importing ROS.

Messages are read by attribute (duck typing), so the same functions serve rclpy messages in the
nodes and rosbags messages read from bags. The trajectories and paths the nodes send at every
update are written straight to CDR bytes with numpy (rclpy publishes serialised messages), which
saves building a Python object per point; this module never imports a message package.
"""

from __future__ import annotations

from collections.abc import Sequence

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


class _Cdr:
    """Little-endian CDR (XCDR1, as ROS 2 sends it): primitives aligned to their size from byte 4."""

    def __init__(self) -> None:
        self.data = bytearray(b"\x00\x01\x00\x00")  # encapsulation: CDR, little endian

    def align(self, size: int) -> None:
        self.data += b"\x00" * (-(len(self.data) - 4) % size)

    def uint32(self, value: int) -> None:
        self.align(4)
        self.data += int(value).to_bytes(4, "little", signed=False)

    def int32(self, value: int) -> None:
        self.align(4)
        self.data += int(value).to_bytes(4, "little", signed=True)

    def string(self, value: str) -> None:
        encoded = value.encode() + b"\x00"
        self.uint32(len(encoded))
        self.data += encoded

    def doubles(self, values: np.ndarray) -> int:
        """A float64 sequence; returns the byte offset of its first element."""
        self.uint32(len(values))
        if len(values):
            self.align(8)
        offset = len(self.data)
        self.data += np.asarray(values, dtype="<f8").tobytes()
        return offset


def encode_joint_trajectory(
    stamp: int,
    frame_id: str,
    joint_names: Sequence[str],
    times: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray | None = None,
) -> bytes:
    """A ``trajectory_msgs/JointTrajectory`` serialised as CDR, built with numpy (no message objects).

    Publishing these bytes (``Publisher.publish`` takes serialised messages) saves building one
    Python object per point, which dominates the synthesiser's time at hundreds of updates a second.
    """
    positions = np.asarray(positions, dtype=float)
    count, joints = positions.shape
    cdr = _Cdr()
    sec, nanosec = split_ns(stamp)
    cdr.int32(sec)
    cdr.uint32(nanosec)
    cdr.string(frame_id)
    cdr.uint32(len(joint_names))
    for name in joint_names:
        cdr.string(name)
    cdr.uint32(count)
    velocities = None if velocities is None else np.asarray(velocities, dtype=float)
    ns = durations_ns(times)
    if count == 0:
        return bytes(cdr.data)
    # Points repeat one layout (or two, alternating) once past at most two points: find it on a
    # template, write the points before it one by one, fill the rest in with numpy.
    done = 0
    while (layout := _point_layout(cdr, joints, velocities is not None)) is None:
        _encode_points_one_by_one(cdr, ns[done : done + 1], positions[done : done + 1], _rows(velocities, done, 1))
        done += 1
        if done == count:
            return bytes(cdr.data)
    template, slots = layout
    group = len(slots)
    groups = (count - done) // group
    block = np.empty((groups, template.shape[0]), dtype=np.uint8)
    block[:] = template
    used = done + groups * group
    for g, (position, velocity, time_slot) in enumerate(slots):
        rows = slice(done + g, used, group)
        columns = [(position, positions[rows])] + ([(velocity, velocities[rows])] if velocities is not None else [])
        for slot, values in columns:
            values = np.ascontiguousarray(values, dtype="<f8")
            block[:, slot : slot + 8 * joints] = values.view(np.uint8).reshape(groups, -1)
        block[:, time_slot : time_slot + 4] = (ns[rows] // NS).astype("<i4").view(np.uint8).reshape(groups, 4)
        block[:, time_slot + 4 : time_slot + 8] = (ns[rows] % NS).astype("<u4").view(np.uint8).reshape(groups, 4)
    cdr.data += block.tobytes()
    rest = count - used
    return _encode_points_one_by_one(cdr, ns[used:], positions[used:], _rows(velocities, used, rest))


def _rows(values: np.ndarray | None, start: int, count: int) -> np.ndarray | None:
    return None if values is None else values[start : start + count]


def _point_layout(cdr: _Cdr, joints: int, with_velocity: bool) -> tuple[np.ndarray, list[tuple[int, int, int]]] | None:
    """Bytes and slots (positions, velocities, time) of 1 or 2 points that end 8-aligned, from here."""
    for group in (1, 2):
        template = _Cdr()
        template.data = bytearray(cdr.data)
        begin = len(template.data)
        slots = []
        for _ in range(group):
            position = template.doubles(np.zeros(joints)) - begin
            velocity = template.doubles(np.zeros(joints if with_velocity else 0)) - begin
            template.doubles(np.zeros(0))  # accelerations
            template.doubles(np.zeros(0))  # effort
            template.int32(0)
            slots.append((position, velocity, len(template.data) - 4 - begin))
            template.uint32(0)
        if (len(template.data) - begin) % 8 == 0:
            return np.frombuffer(bytes(template.data[begin:]), dtype=np.uint8), slots
    return None


def _encode_points_one_by_one(cdr: _Cdr, ns: np.ndarray, positions: np.ndarray, velocities: np.ndarray | None) -> bytes:
    """Points one after another (those before the repeating layout, and an odd one left at the end)."""
    for k in range(positions.shape[0]):
        cdr.doubles(positions[k])
        cdr.doubles(velocities[k] if velocities is not None else np.zeros(0))
        cdr.doubles(np.zeros(0))
        cdr.doubles(np.zeros(0))
        cdr.int32(int(ns[k]) // NS)
        cdr.uint32(int(ns[k]) % NS)
    return bytes(cdr.data)


def encode_path(stamp: int, frame_id: str, axes: Sequence[str], positions: np.ndarray) -> bytes:
    """A ``nav_msgs/Path`` serialised as CDR: one pose per row of ``positions`` ``(P, len(axes))``.

    Every pose carries the path's header; axes not given are 0, orientations the identity.
    """
    positions = np.asarray(positions, dtype=float)
    xyz = np.zeros((positions.shape[0], 7))
    xyz[:, [AXES.index(axis) for axis in axes]] = positions
    xyz[:, 6] = 1.0  # quaternion w
    sec, nanosec = split_ns(stamp)
    cdr = _Cdr()
    cdr.int32(sec)
    cdr.uint32(nanosec)
    cdr.string(frame_id)
    cdr.uint32(positions.shape[0])
    for row in xyz:
        cdr.int32(sec)
        cdr.uint32(nanosec)
        cdr.string(frame_id)
        cdr.align(8)
        cdr.data += row.astype("<f8").tobytes()
    return bytes(cdr.data)
