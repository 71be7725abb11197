"""Between ROS messages and arrays, without importing ROS.

Messages are read by attribute (duck typing), so the same functions serve rclpy messages in the
nodes and rosbags messages read from bags. The trajectories and paths the nodes send at every
update are written straight to CDR bytes with numpy (rclpy publishes serialised messages), which
saves building a Python object per point; this module never imports a message package.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hdb_collab.core.demonstrations import first_repeated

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
    if not axes or any(axis not in AXES for axis in axes):
        raise ConversionError(f"human axes must be distinct names among {list(AXES)}, got {list(axes)}")
    if (repeated := first_repeated(axes)) is not None:
        raise ConversionError(
            f"human axes must be distinct names among {list(AXES)}: {repeated!r} twice in {list(axes)}"
        )
    return axes


def pose_position(pose_stamped: object, axes: Sequence[str]) -> np.ndarray:
    """The position ``(len(axes),)`` of a ``geometry_msgs/PoseStamped`` along ``axes``."""
    position = pose_stamped.pose.position
    return np.array([getattr(position, axis) for axis in axes], dtype=float)


def joint_values(names: Sequence[str], values: Sequence[float], wanted: Sequence[str], field: str) -> np.ndarray:
    """``values`` (one per entry of ``names``) reordered as ``wanted``; raises naming a missing joint.

    A joint named twice is refused: which of its values is the joint's cannot be told.
    """
    if len(values) != len(names):
        raise ConversionError(f"{field} has {len(values)} values for {len(names)} joint names")
    if (repeated := first_repeated(names)) is not None:
        raise ConversionError(f"{field} names joint {repeated!r} more than once ({list(names)})")
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in wanted if name not in index]
    if missing:
        raise ConversionError(f"joint(s) {missing} missing from {field} (has {list(names)})")
    return np.asarray(values, dtype=float)[[index[name] for name in wanted]]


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
    if any(len(point.positions) != len(names) for point in points):  # uneven points would fail inside numpy
        raise ConversionError(f"trajectory points do not all have {len(names)} positions")
    positions = np.array([list(point.positions) for point in points], dtype=float).reshape(len(points), len(names))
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


def _padding(at: int, size: int) -> int:
    """Bytes from offset ``at`` to the next multiple of ``size``, counted after the 4-byte CDR header."""
    return -(at - 4) % size


class _Cdr:
    """Little-endian CDR (XCDR1, as ROS 2 sends it): primitives aligned to their size from byte 4."""

    def __init__(self) -> None:
        self.data = bytearray(b"\x00\x01\x00\x00")  # encapsulation: CDR, little endian

    def align(self, size: int) -> None:
        self.data += b"\x00" * _padding(len(self.data), size)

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


@dataclass(frozen=True)
class DecodedTrajectory:
    """A ``trajectory_msgs/JointTrajectory`` read from CDR bytes: header, names and point arrays."""

    stamp_ns: int
    frame_id: str
    joint_names: list[str]
    times: np.ndarray  # (K,) seconds from start
    positions: np.ndarray  # (K, J)
    velocities: np.ndarray | None  # (K, J), None unless every point has one per joint
    # (K, 4): each point's positions, velocities, accelerations and effort as sent, counted (a
    # controller rejects a point whose velocities or accelerations are neither empty nor one per
    # joint, or that has any effort)
    field_lengths: np.ndarray


class _CdrReader:
    """Reads what ``_Cdr`` writes; every read is bounds-checked (``ConversionError``)."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        if len(data) < 4 or data[1] != 1:
            raise ConversionError("not a little-endian CDR message")
        self.offset = 4

    def align(self, size: int) -> None:
        self.offset += _padding(self.offset, size)

    def _take(self, size: int) -> int:
        at = self.offset
        if at + size > len(self.data):
            raise ConversionError(f"the message ends at byte {len(self.data)}, {at + size} needed")
        self.offset = at + size
        return at

    def uint32(self) -> int:
        self.align(4)
        at = self._take(4)
        return int.from_bytes(self.data[at : at + 4], "little", signed=False)

    def int32(self) -> int:
        self.align(4)
        at = self._take(4)
        return int.from_bytes(self.data[at : at + 4], "little", signed=True)

    def string(self) -> str:
        size = self.uint32()
        at = self._take(size)
        if size == 0 or self.data[at + size - 1] != 0:
            raise ConversionError("a string is not NUL-terminated")
        return self.data[at : at + size - 1].decode(errors="replace")

    def doubles(self) -> tuple[int, int, int]:
        """A float64 sequence: its element count, the byte offset of that count and of its first element."""
        self.align(4)
        counted_at = self.offset
        count = self.uint32()
        if count:
            self.align(8)
        return count, counted_at, self._take(8 * count)

    def point(self) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, int, int]]:
        """One ``JointTrajectoryPoint``: its four sequence lengths, the offsets of those lengths
        (the first is where the point starts) and the offsets of positions, velocities and
        time_from_start."""
        (n_p, c_p, at_p), (n_v, c_v, at_v), (n_a, c_a, _), (n_e, c_e, _) = (self.doubles() for _ in range(4))
        self.align(4)
        at_t = self._take(8)
        return (n_p, n_v, n_a, n_e), (c_p, c_v, c_a, c_e), (at_p, at_v, at_t)


def decode_joint_trajectory(data: bytes) -> DecodedTrajectory:
    """CDR bytes of a ``trajectory_msgs/JointTrajectory`` (a raw subscription's) as arrays.

    Deserialising into message objects costs rclpy a Python object per point (0.6 ms for a
    100-point path, 6 ms for 1000 points); here the points are read with numpy: the first
    few one by one, which fixes their layout (it repeats every one or two points), then every
    point's four sequence lengths are checked where that layout puts them and the values
    gathered at once. Points that break the pattern are read one by one.
    """
    data = data if isinstance(data, bytes) else bytes(data)
    reader = _CdrReader(data)
    sec = reader.int32()
    nanosec = reader.uint32()
    frame_id = reader.string()
    names = [reader.string() for _ in range(reader.uint32())]
    count = reader.uint32()
    if count == 0:
        raise ConversionError("the trajectory has no points")
    if count > len(data):
        raise ConversionError(f"the trajectory claims {count} points in {len(data)} bytes")
    lengths, fields, slots = [], [], []
    _read_points(reader, 1 if count > 4 else count, lengths, fields, slots)
    if count > 4:
        lengths, slots = _repeated_points(reader, data, count, lengths, fields, slots)
    lengths, slots = np.asarray(lengths), np.asarray(slots)
    joints = len(names)
    if np.any(lengths[:, 0] != joints):
        raise ConversionError(f"trajectory points do not all have {joints} positions")
    buffer = np.frombuffer(data, dtype=np.uint8)
    span = np.arange(8 * joints)

    def gathered(column: int) -> np.ndarray:
        return buffer[slots[:, column, None] + span].view("<f8").reshape(count, joints)

    time_bytes = buffer[slots[:, 2, None] + np.arange(8)]
    seconds = np.ascontiguousarray(time_bytes[:, :4]).view("<i4")[:, 0].astype(np.int64)
    nanoseconds = np.ascontiguousarray(time_bytes[:, 4:]).view("<u4")[:, 0].astype(np.int64)
    times = (seconds * NS + nanoseconds) / NS
    velocities = gathered(1) if np.all(lengths[:, 1] == joints) else None
    return DecodedTrajectory(sec * NS + nanosec, frame_id, names, times, gathered(0), velocities, lengths)


def _repeated_points(
    reader: _CdrReader, data: bytes, count: int, lengths: list, fields: list, slots: list
) -> tuple[np.ndarray, np.ndarray]:
    """Every point's lengths ``(K, 4)`` and slots ``(K, 3)``, from the first point read.

    A point's layout depends only on its lengths and on whether it starts 8-aligned; that
    alignment settles into a cycle of one or two points from the second point on. Points 1-3
    are laid out as if they had the first point's lengths (no reading), and points 1 and 2 then
    give the layout of all later ones, which is checked where it puts every point's four length
    fields. Points that break it are read one by one.
    """
    laid_fields, laid_slots, at = [fields[0]], [slots[0]], reader.offset
    for _ in range(3):  # points 1-3
        point_fields, point_slots, at = _point_at(at, lengths[0])
        laid_fields.append(point_fields)
        laid_slots.append(point_slots)
    starts = [point_fields[0] for point_fields in laid_fields]  # a point starts with its positions' length
    first, stride = starts[1], starts[3] - starts[1]
    k = np.arange(count - 1)  # points 1 ..
    phase = k % 2
    base = first + (k // 2) * stride + np.where(phase == 1, starts[2] - first, 0)
    relative_fields = np.array([np.array(laid_fields[i]) - starts[i] for i in (1, 2)])
    relative_slots = np.array([np.array(laid_slots[i]) - starts[i] for i in (1, 2)])
    sizes = (starts[2] - starts[1], starts[3] - starts[2])
    end = int(base[-1]) + sizes[phase[-1]]
    if end <= len(data) and stride % 8 == 0:
        buffer = np.frombuffer(data, dtype=np.uint8)
        field_at = base[:, None] + relative_fields[phase]
        found = buffer[field_at[:, :, None] + np.arange(4)].view("<u4")[..., 0]
        if np.all(found == lengths[0]):
            reader.offset = end
            every = np.broadcast_to(np.array(lengths[0]), (count, 4))
            return every, np.vstack([slots[:1], base[:, None] + relative_slots[phase]])
    _read_points(reader, count - 1, lengths, fields, slots)  # the pattern broke: one by one
    return np.array(lengths), np.array(slots)


def _point_at(at: int, lengths: tuple[int, ...]) -> tuple[tuple[int, ...], tuple[int, int, int], int]:
    """Where ``_CdrReader.point`` would find a point's length fields and slots, and where the point
    ends, for a point with ``lengths`` starting at byte ``at``."""
    counted, elements = [], []
    for n in lengths:
        at += _padding(at, 4)
        counted.append(at)
        at += 4
        if n:
            at += _padding(at, 8)
        elements.append(at)
        at += 8 * n
    at += _padding(at, 4)
    return tuple(counted), (elements[0], elements[1], at), at + 8


def _read_points(reader: _CdrReader, count: int, lengths: list, fields: list, slots: list) -> None:
    """Read ``count`` points one by one, appending their lengths, length offsets and slots."""
    for _ in range(count):
        found_lengths, found_fields, found_slots = reader.point()
        lengths.append(found_lengths)
        fields.append(found_fields)
        slots.append(found_slots)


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
