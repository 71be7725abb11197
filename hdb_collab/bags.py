"""rosbag2 (MCAP) bags with ``rosbags``: raw reading and writing, and demonstrations from bags.

A demonstration bag holds the human on a ``geometry_msgs/PoseStamped`` topic and the robot on a
``sensor_msgs/JointState`` topic. Each bag becomes one demonstration: the robot's joints (matched
by name, each from the messages that carry it) are interpolated at the human stamps over the span
both streams cover, then both are resampled to one period; a gap in either stream that would
bridge a sample used over longer than ``MAX_GAP_INTERVALS`` of its intervals (``MIN_GAP_BOUND`` s
at least) refuses the bag instead.
Bags are written as ``ros2 bag`` of Jazzy writes them: metadata version 9, offered QoS per topic,
zstd chunks in the MCAP file.
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path, PurePath
from typing import BinaryIO

import numpy as np
import yaml
from backports import zstd
from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from hdb_collab.core.atomic import remove_empty
from hdb_collab.core.demonstrations import Demonstration, DemonstrationError, state_vectors
from hdb_collab.core.model_file import file_sha256
from hdb_collab.core.stop_signals import held_signals
from hdb_collab.live.conversions import (
    NS,
    ConversionError,
    check_axes,
    joint_values,
    pose_position,
    split_ns,
    stamp_ns,
)

POSE = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
METADATA = "metadata.yaml"
VERSION = 9
INFINITE = QosTime(sec=9223372036, nsec=854775807)  # RMW_DURATION_INFINITE, as ros2 bag writes it
# The latest stamp a message header holds: builtin_interfaces/Time has int32 seconds (2038-01-19);
# the MCAP log time, a uint64 of nanoseconds, holds more. Stamps before the epoch fit neither.
MAX_STAMP_NS = (2**31 - 1) * NS + NS - 1


class BagError(ValueError):
    """A bag cannot be read or written as asked; the message names the bag and topic."""


@cache
def typestore() -> Typestore:
    """Message types of ROS 2 Jazzy (common_interfaces), for (de)serialising CDR."""
    return get_typestore(Stores.ROS2_JAZZY)


def make_qos(*, reliable: bool = True, transient_local: bool = False, depth: int = 10) -> Qos:
    """An offered QoS profile as a bag records it (infinite deadline, lifespan and lease)."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        deadline=INFINITE,
        lifespan=INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=INFINITE,
        avoid_ros_namespace_conventions=False,
    )


@dataclass(frozen=True)
class Topic:
    """One topic of a bag: name, type and the QoS profiles offered by its publishers."""

    name: str
    msgtype: str
    offered_qos: tuple[Qos, ...] = ()


@dataclass(frozen=True)
class BagMessage:
    """One message: topic, bag timestamp (receive time, ns) and the serialised CDR bytes."""

    topic: str
    msgtype: str
    timestamp: int
    data: bytes

    def decode(self) -> object:
        return typestore().deserialize_cdr(self.data, self.msgtype)


def is_bag(path: Path) -> bool:
    return path.is_dir() and (path / METADATA).is_file()


def find_bag_folders(paths: Iterable[str | Path]) -> tuple[list[Path], dict[str, str]]:
    """Bag folders among ``paths``: each a bag folder, a folder of bag folders (a task's, taken in
    name order), or a folder of such task folders (``bags/handover``: ``chest``, ``bin``, ...).

    Returns the bags and, for every path that is not usable, why: missing, not a bag, a sub-folder
    with MCAP files but no metadata, a task folder without bags (beside tasks with bags), a bag
    given twice.
    """
    bags: list[Path] = []
    bad: dict[str, str] = {}
    for entry in paths:
        path = Path(entry)
        try:
            if not path.exists():
                bad[str(path)] = f"{path} does not exist"
            elif is_bag(path):
                bags.append(path)
            elif inner := _bags_in(path, bad):
                bags.extend(inner)
            elif by_task := _task_bags(path, bad):
                bags.extend(by_task)
            else:
                bad[str(path)] = (
                    f"{path} is neither a bag folder (with {METADATA}) nor a folder of bag folders, nor of such folders"
                )
        except OSError as error:  # a folder the user may not look into: the builder stopped on a traceback
            bad[str(path)] = f"{path}: cannot read {error.filename}: {_strerror(error)}"
    unique: list[Path] = []
    for bag in bags:
        if bag.resolve() in {b.resolve() for b in unique}:
            bad[str(bag)] = f"bag {bag} is given twice"
        else:
            unique.append(bag)
    return unique, bad


def _sub_folders(path: Path) -> list[Path]:
    """The folders in ``path``, in name order; hidden ones (``.git``, an editor's) are no bag or task."""
    return sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith(".")) if path.is_dir() else []


def _bags_in(folder: Path, bad: dict[str, str]) -> list[Path]:
    """The bag folders directly in ``folder``, in name order; sub-folders that hold MCAP files but no
    metadata go into ``bad`` when there are bags beside them."""
    folders = _sub_folders(folder)
    inner = [p for p in folders if is_bag(p)]
    if inner:
        for broken in folders:
            if not is_bag(broken) and any(broken.glob("*.mcap")):
                bad[str(broken)] = f"bag {broken} has MCAP files but no {METADATA}"
    return inner


def _task_bags(path: Path, bad: dict[str, str]) -> list[Path]:
    """The bags of every task folder in ``path``, tasks and bags in name order. When some task has
    bags, each task folder without one goes into ``bad`` saying why (``_no_bags``): left out silently,
    its task was missing from the model and nothing said so."""
    found = {folder: _bags_in(folder, bad) for folder in _sub_folders(path)}
    if not any(found.values()):
        return []
    for folder, inner in found.items():
        if not inner:
            _no_bags(folder, bad)
    return [bag for inner in found.values() for bag in inner]


def _no_bags(folder: Path, bad: dict[str, str]) -> None:
    """Put the task ``folder``, which has no bag folder directly inside, into ``bad`` saying why, and
    its sub-folders with MCAP files but no metadata (a recorder killed before writing it) as bad bags."""
    folders = _sub_folders(folder)
    broken = [p for p in folders if any(p.glob("*.mcap"))]  # none of them is a bag
    deeper = [p for p in folders if any(is_bag(q) for q in _sub_folders(p))]
    why = f"task folder {folder} has no bag folder (with {METADATA}) directly inside, so its task is left out"
    if broken:
        names = ", ".join(p.name for p in broken)
        why += f": {len(broken)} sub-folder(s) with MCAP files but no {METADATA} ({names})"
    if deeper:
        why += f"{';' if broken else ':'} bag folders one level deeper, in {', '.join(p.name for p in deeper)}"
    bad[str(folder)] = why
    for p in broken:
        bad[str(p)] = f"bag {p} has MCAP files but no {METADATA}"


def bag_folders(paths: Iterable[str | Path]) -> list[Path]:
    """Each path a bag folder, a folder of bag folders or a folder of those (``find_bag_folders``)."""
    bags, bad = find_bag_folders(paths)
    if bad:
        raise BagError("; ".join(bad.values()))
    return bags


def read_topics(bag: str | Path) -> list[Topic]:
    """The topics of a bag with their recorded offered QoS."""
    with _open(bag) as reader:
        return [_topic_of(connection) for connection in reader.connections]


def read_messages(bag: str | Path, topics: Sequence[str] | None = None) -> list[BagMessage]:
    """All messages of ``topics`` (default: every topic), in timestamp order."""
    with _open(bag) as reader:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        if topics is not None:
            missing = sorted(set(topics) - {c.topic for c in connections})
            if missing:
                raise BagError(f"bag {bag}: no topic {missing} (has {sorted({c.topic for c in reader.connections})})")
        if not connections:
            return []
        return [
            BagMessage(c.topic, c.msgtype, timestamp, bytes(data))
            for c, timestamp, data in reader.messages(connections=connections)
        ]


@contextmanager
def _open(bag: str | Path) -> Iterator[Reader]:
    """rosbags' ``Reader`` of ``bag``, open; what fails opening or reading it is a ``BagError`` naming
    the file and the real cause (``_failure``): rosbags' own words leave it to guess ("Some database
    files are missing: [...]", a YAML error over eight lines)."""
    bag = Path(bag)
    try:
        reader = Reader(bag)
        reader.open()
    except Exception as error:  # noqa: BLE001 - rosbags' errors vary; _failure looks for the cause
        raise _failure(bag, f"cannot open bag {bag}: {error}") from None
    try:
        yield reader
    except BagError:
        raise
    except Exception as error:  # noqa: BLE001 - rosbags', mcap's and zstd's errors for a damaged file vary
        raise _failure(bag, f"bag {bag}: MCAP data is truncated or corrupt ({type(error).__name__}: {error})") from None
    finally:
        reader.close()


def _failure(bag: Path, fallback: str) -> BagError:
    """Why rosbags failed on ``bag``: its metadata or a file it lists cannot be read, is missing, empty
    or not YAML (``_listed_files``), or an MCAP file is damaged (``_check_mcap``); else ``fallback``
    (rosbags' own reason), in one line."""
    if os.path.isdir(bag):
        try:
            for mcap in _listed_files(bag):
                _check_mcap(bag, mcap)
        except BagError as found:
            return found
    return BagError(_one_line(fallback))


def _listed_files(bag: Path) -> list[Path]:
    """The files ``bag``'s metadata lists; a ``BagError`` if it cannot be read (``_opened``), is not
    YAML, lists no files or one that does not exist."""
    with _opened(bag, bag / METADATA) as handle:
        text = handle.read()
    try:
        metadata = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"{error.problem}, line {mark.line + 1} column {mark.column + 1}" if mark and error.problem else error
        raise BagError(f"bag {bag}: {METADATA} is not YAML ({_one_line(str(where))})") from None
    try:
        files = [bag / PurePath(name).name for name in metadata["rosbag2_bagfile_information"]["relative_file_paths"]]
    except (TypeError, KeyError):
        raise BagError(
            f"bag {bag}: {METADATA} is no rosbag2 metadata: it lists no files "
            "(rosbag2_bagfile_information: relative_file_paths)"
        ) from None
    for path in files:
        if not path.exists():
            there = ", ".join(sorted(p.name for p in bag.glob("*.mcap"))) or "no MCAP file"
            raise BagError(f"bag {bag}: {METADATA} lists {path.name}, which does not exist (the folder has {there})")
    return files


@contextmanager
def _opened(bag: Path, path: Path) -> Iterator[BinaryIO]:
    """``path`` of ``bag`` open for reading; a ``BagError`` saying so in one line if it is missing, a
    folder or empty, or the system refuses to open or read it (permission denied, an I/O error)."""
    try:
        with open(path, "rb") as handle:
            if os.fstat(handle.fileno()).st_size == 0:
                raise BagError(f"bag {bag}: {path.name} is empty")
            yield handle
    except FileNotFoundError:
        raise BagError(f"bag {bag}: {path.name} does not exist") from None
    except IsADirectoryError:
        raise BagError(f"bag {bag}: {path.name} is a folder, not a file") from None
    except OSError as error:
        raise BagError(f"bag {bag}: cannot read {path.name}: {_strerror(error)}") from None


def _one_line(text: str) -> str:
    """``text`` with its lines joined: a log line per reason."""
    return " ".join(line.strip() for line in text.splitlines())


def _strerror(error: OSError) -> str:
    """The system's reason, as a message goes on: ``permission denied``."""
    return (error.strerror or str(error)).lower()


def _topic_of(connection: Connection) -> Topic:
    offered = getattr(connection.ext, "offered_qos_profiles", [])
    return Topic(connection.topic, connection.msgtype, tuple(offered))


def _checksummed_zstd(data: bytes) -> bytes:
    """``data`` as a zstd frame that carries its content checksum, which zstd checks as it decompresses."""
    return zstd.compress(data, options={zstd.CompressionParameter.checksum_flag: 1})


class BagWriter:
    """Writes an MCAP bag (metadata version 9); topics are added before their first message.

    rosbags stores no chunk CRC (0, "none stored"), so its chunks' zstd frames carry their content
    checksum instead: without it a bit flipped in a chunk was read as other values about half the time
    (187 of 400 random flips in a demonstration bag), with it every reader refuses the chunk.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._writer = Writer(self.path, version=VERSION, storage_plugin=StoragePlugin.MCAP)
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except WriterError as error:
            raise BagError(f"cannot write bag {self.path}: {error}") from error
        self._writer.storage.compressor = _checksummed_zstd  # rosbags' McapWriter compresses each chunk with it
        self._connections: dict[str, Connection] = {}

    def add_topic(self, topic: Topic) -> None:
        if topic.msgtype not in typestore().types:
            raise BagError(f"bag {self.path}: message type {topic.msgtype} of {topic.name} is not a Jazzy type")
        self._connections[topic.name] = self._writer.add_connection(
            topic.name, topic.msgtype, typestore=typestore(), offered_qos_profiles=list(topic.offered_qos)
        )

    def has_topic(self, name: str) -> bool:
        return name in self._connections

    def write(self, topic: str, timestamp: int, data: bytes) -> None:
        self._writer.write(self._connections[topic], int(timestamp), data)

    def write_message(self, topic: str, timestamp: int, message: object) -> None:
        self.write(topic, timestamp, bytes(typestore().serialize_cdr(message, self._connections[topic].msgtype)))

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self._writer.abort()


def restamp(message: BagMessage, offset_ns: int) -> bytes:
    """The message's bytes with its ``header.stamp`` moved by ``offset_ns`` (unchanged without a header)."""
    if offset_ns == 0:
        return message.data
    decoded = message.decode()
    header = getattr(decoded, "header", None)
    if header is None or not hasattr(header, "stamp"):
        return message.data
    Time = type(header.stamp)  # noqa: N806 - a message class
    sec, nanosec = split_ns(stamp_ns(header.stamp) + offset_ns)
    header.stamp = Time(sec=sec, nanosec=nanosec)
    return bytes(typestore().serialize_cdr(decoded, message.msgtype))


# --- demonstrations ---------------------------------------------------------------------------

# A demonstration lasting less than this share of the bags' median duration is refused: it is a
# recording cut short (the person left, the recorder died), not a demonstration of the same task.
MIN_RELATIVE_DURATION = 0.25

# The human and the robot are two independent streams: their first and last stamps never line up.
# A pose at most this many robot intervals (the median interval of the robot's stamps) before the
# robot's first stamp or after its last one takes the robot's first or last value: the robot moves
# no more in that time than between two of its own samples, and the pose is kept. Poses further
# out are dropped (the demonstration is the span both streams cover).
EDGE_HOLD_INTERVALS = 1.0
# A bag whose robot stamps leave more than this share of the poses' time span uncovered is refused:
# that much of the person's movement has no robot to pair with (the robot's recording started late
# or stopped early). Robot messages outside the poses' span are simply not used.
MAX_UNCOVERED_SHARE = 0.1
# Within that span the joints are interpolated linearly at the pose stamps, and both onto the sample
# period: across a gap in either stream that is a straight line nobody demonstrated (a 2 s tracker
# dropout learnt as a 2 s straight reach). A gap is judged by what bridging it does to the samples
# used (``_check_gaps``), against a bound of ``MAX_GAP_INTERVALS`` of the stream's median interval,
# counted in whole intervals (half an interval of slack: stamp jitter does not turn 9 lost messages
# into a refusal), and never less than ``MIN_GAP_BOUND`` seconds. Tied to the stream's interval, one
# default fits a 500 Hz robot and a 30 Hz camera alike: any stream may lose 9 messages in a row and
# a 2 s dropout of any stream faster than 5.25 Hz is refused; linear interpolation over 10 intervals
# errs 100 times what it errs between two of the stream's own samples.
MAX_GAP_INTERVALS = 10.0
# The floor of the bound, seconds. A median interval says little when stamps come in bursts (a 240 Hz
# tracker stamped on receipt 4 at a time: median 0.1 ms) or when a tracker slows down for a while
# (100 Hz, then 9 Hz): bridging g = 0.15 s errs by at most a g^2 / 8, 8 mm for a hand accelerating
# at a = 2.7 m/s^2 (the peak of a 0.3 m minimum-jerk reach in 0.8 s), a fifth of what bridging 10
# intervals of a 30 Hz camera may err.
# It still refuses a 0.5 s joint_states stall and a 2 s tracker dropout whatever their rate.
MIN_GAP_BOUND = 0.15
# A stream with fewer intervals than this has no median interval to trust (of 2 or 3 messages the
# gap is the median): its bound is ``MIN_GAP_BOUND``.
MIN_RATE_INTERVALS = 10
# A joint-state gap whose two ends have the same positions (to this, radians or metres) is bridged
# exactly when the driver publishes on change only, as a robot standing still: it is never refused.
# A driver publishing at a fixed rate repeats equal messages while the robot stands still; in its
# stream a gap with equal ends is a dropout like any other (the robot may have gone and come back).
STILL_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class RecordedDemonstration:
    """One bag's human positions ``(N, k)`` at their stamps and robot joints ``(N, J)`` at the same stamps."""

    name: str
    stamps: np.ndarray  # (N,) integer nanoseconds of the human poses
    human: np.ndarray
    robot: np.ndarray
    robot_velocities: np.ndarray | None
    human_axes: tuple[str, ...]
    joint_names: tuple[str, ...]
    source: Path
    frame_id: str = ""  # the frame of the human poses
    all_joint_names: tuple[str, ...] = ()  # every joint the bag's robot messages name, in the order first named
    trimmed: tuple[int, int] = (0, 0)  # poses dropped at the start and at the end: the robot did not cover them

    @property
    def duration(self) -> float:
        return float(self.stamps[-1] - self.stamps[0]) / NS


def _check_rising(bag: Path, topic: str, stamps: np.ndarray, numbers: np.ndarray | None = None) -> None:
    """Header stamps must rise strictly; the message names the first offending message.

    ``numbers`` ``(len(stamps),)``: each stamp's message number on the topic (default: its index).
    """
    steps = np.diff(stamps)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        number = np.arange(len(stamps)) if numbers is None else numbers
        how = "repeats the stamp of" if steps[k - 1] == 0 else "is stamped earlier than"
        raise BagError(
            f"bag {bag}: header stamps on {topic} are out of order or repeated: message {number[k]} "
            f"({stamps[k] / NS:.9f} s) {how} message {number[k - 1]} ({stamps[k - 1] / NS:.9f} s); "
            f"{int(np.sum(steps <= 0))} such message(s)"
        )


def _covered_poses(
    bag: Path,
    human_topic: str,
    robot_topic: str,
    h_stamps: np.ndarray,
    r_stamps: Sequence[np.ndarray],
    max_uncovered_share: float,
) -> slice:
    """The poses every robot series' stamps cover (each within ``EDGE_HOLD_INTERVALS`` of its own
    intervals), as a slice; ``r_stamps``: one array of stamps per series (``_joint_series``).

    Raises ``BagError`` naming both topics and spans when fewer than 2 poses, or less than
    ``1 - max_uncovered_share`` of the poses' time span, are covered.
    """
    first, stop = 0, len(h_stamps)
    for stamps in r_stamps:
        hold = EDGE_HOLD_INTERVALS * float(np.median(np.diff(stamps)))
        first = max(first, int(np.searchsorted(h_stamps, stamps[0] - hold, side="left")))
        stop = min(stop, int(np.searchsorted(h_stamps, stamps[-1] + hold, side="right")))
    r_first, r_last = max(int(s[0]) for s in r_stamps), min(int(s[-1]) for s in r_stamps)
    span = float(h_stamps[-1] - h_stamps[0])
    kept = float(h_stamps[stop - 1] - h_stamps[first]) if stop - first >= 2 else 0.0
    uncovered = 1.0 - kept / span
    if stop - first < 2 or uncovered > max_uncovered_share:
        raise BagError(
            f"bag {bag}: the robot on {robot_topic} ({r_first / NS:.3f}-{r_last / NS:.3f} s) does not "
            f"cover {uncovered:.1%} of the time span of {human_topic} ({h_stamps[0] / NS:.3f}-"
            f"{h_stamps[-1] / NS:.3f} s), more than the {max_uncovered_share:.1%} a demonstration may lose"
        )
    return slice(first, stop)


def check_max_stream_gap(max_stream_gap: float | None) -> None:
    """A bound on the gaps is ``None`` (relative to each stream's interval) or positive seconds."""
    if max_stream_gap is not None and not (np.isfinite(max_stream_gap) and max_stream_gap > 0):
        raise BagError(f"max_stream_gap must be positive and finite (seconds), got {max_stream_gap}")


def gap_bound(stamps: np.ndarray, max_stream_gap: float | None) -> tuple[float, str]:
    """The longest gap allowed in a stream with these ``stamps`` (ns), in ns, and why, for the message.

    ``max_stream_gap`` seconds if given; else the larger of ``MIN_GAP_BOUND`` and
    ``MAX_GAP_INTERVALS + 0.5`` median intervals (``MIN_GAP_BOUND`` alone below
    ``MIN_RATE_INTERVALS`` intervals).
    """
    if max_stream_gap is not None:
        return max_stream_gap * NS, "max_stream_gap"
    floor = MIN_GAP_BOUND * NS
    if len(stamps) - 1 < MIN_RATE_INTERVALS:
        return floor, f"the floor of {MIN_GAP_BOUND:g} s: {len(stamps) - 1} interval(s) are too few for a median"
    median = float(np.median(np.diff(stamps)))
    relative = (MAX_GAP_INTERVALS + 0.5) * median
    if relative >= floor:
        return relative, f"{MAX_GAP_INTERVALS:g} x its median interval {median / NS:.4f} s, in whole intervals"
    less = f"{MAX_GAP_INTERVALS:g} x its median interval {median / NS:.4f} s is less"
    return floor, f"the floor of {MIN_GAP_BOUND:g} s; {less}"


def _check_gaps(
    bag: Path,
    topic: str,
    stamps: np.ndarray,
    span: tuple[int, int],
    origin: int,
    max_stream_gap: float | None,
    used: np.ndarray | None = None,
    values: np.ndarray | None = None,
    numbers: np.ndarray | None = None,
) -> None:
    """No gap between consecutive ``stamps`` may bridge a sample used further than the bound (``gap_bound``).

    ``used`` ``(M,)`` (ns): the instants the stream is interpolated at (the robot's: the poses kept).
    A sample at ``t`` in the gap ``(a, b)`` is bridged as well as the middle of a gap of
    ``2 sqrt((t - a) (b - t))`` (linear interpolation errs at most ``M (t - a) (b - t) / 2``, ``M``
    the curvature): a gap is as long as its worst sample makes it, and one only grazing the kept span
    at its edge (a stale first message) costs little. ``used`` ``None`` (the poses, resampled
    everywhere in ``span``): every gap within ``span`` counts in full. A gap whose end ``values``
    ``(len(stamps), J)`` are equal within ``STILL_TOLERANCE`` is bridged exactly and counts nothing,
    in a stream published on change (no two consecutive messages equal at its own pace).
    The message names the first gap over the bound, from ``origin``, by the message numbers on the
    topic (``numbers`` ``(len(stamps),)``; default: the stamps' indices).
    """
    steps = np.diff(stamps)
    bound, why = gap_bound(stamps, max_stream_gap)
    if used is None:
        bridged = np.where((stamps[1:] > span[0]) & (stamps[:-1] < span[1]), steps, 0).astype(float)
    else:
        k = np.searchsorted(stamps, used, side="right") - 1  # stamps[k] <= t < stamps[k + 1]
        inside = (k >= 0) & (k < len(steps))
        k, t = k[inside], used[inside]
        length = 2.0 * np.sqrt((t - stamps[k]).astype(float) * (stamps[k + 1] - t).astype(float))
        bridged = np.zeros(len(steps))
        np.maximum.at(bridged, k, length)
    if values is not None:
        same = np.all(np.abs(np.diff(values, axis=0)) <= STILL_TOLERANCE, axis=1)
        # Published on change (no equal messages at the stream's own pace): equal ends are a still robot.
        if not np.any(same & (steps <= 2 * np.median(steps)) & (bridged <= bound)):
            bridged[same] = 0.0
    gaps = np.flatnonzero(bridged > bound)
    if gaps.size == 0:
        return
    k = int(gaps[0])
    number = np.arange(len(stamps)) if numbers is None else numbers
    edge = (
        f" (it reaches past the first or last pose kept: the poses in it are bridged as at the middle of a "
        f"{bridged[k] / NS:.3f} s gap)"
        if stamps[k] < span[0] or stamps[k + 1] > span[1]
        else ""
    )
    more = f"; {gaps.size} gaps over the bound, the longest {steps[gaps].max() / NS:.3f} s" if gaps.size > 1 else ""
    raise BagError(
        f"bag {bag}: {topic} has a gap of {steps[k] / NS:.3f} s between messages {number[k]} and {number[k + 1]}, "
        f"{(stamps[k] - origin) / NS:.3f}-{(stamps[k + 1] - origin) / NS:.3f} s after the bag's first stamp"
        f"{edge}, longer than the bound of {bound / NS:.3f} s ({why}){more}: bridging it would invent a "
        "straight line nobody demonstrated"
    )


def check_mcap_crcs(bag: Path) -> None:
    """Read every MCAP file of ``bag`` checking its CRCs (where the writer stored them; ros2 bag does).

    rosbags reads without checking them, so a damaged chunk could otherwise pass as garbled messages.
    """
    for mcap in mcap_files(bag):
        _check_mcap(bag, mcap)


def mcap_files(bag: Path) -> list[Path]:
    """The MCAP files ``bag``'s metadata lists, which rosbags reads: by name, so also where the folder
    may be entered but not listed (chmod 111), where a glob found none and the files went unchecked."""
    return sorted(path for path in _listed_files(bag) if path.suffix == ".mcap")


def _check_mcap(bag: Path, mcap: Path) -> None:
    """Read ``mcap`` of ``bag`` through with its CRCs checked; a ``BagError`` if it cannot be read
    (``_opened``) or is damaged."""
    from mcap.stream_reader import StreamReader

    with _opened(bag, mcap) as handle:
        try:
            for _ in StreamReader(handle, validate_crcs=True).records:
                pass
        except OSError:
            raise  # the system's, not the file's: _opened says what
        except Exception as error:  # noqa: BLE001 - mcap's errors for a damaged file vary
            why = str(error) or "the file ends in the middle of a record"
            raise BagError(
                f"bag {bag}: MCAP file {mcap.name} is truncated or corrupt ({type(error).__name__}: {why})"
            ) from None


def _decoded(bag: Path, topic: str, messages: list[BagMessage]) -> list[object]:
    try:
        return [m.decode() for m in messages]
    except Exception as error:  # noqa: BLE001 - any CDR decoding failure is a corrupt message
        raise BagError(f"bag {bag}: a message on {topic} cannot be decoded ({type(error).__name__}: {error})") from None


@dataclass(frozen=True, eq=False)
class _JointSeries:
    """Wanted joints the same robot messages carry, read from those messages only: the joints'
    ``columns`` among the wanted, the messages' ``numbers`` on the topic ``(M,)``, their header
    ``stamps`` ``(M,)`` (ns), ``positions`` ``(M, j)`` and ``velocities`` ``(M, j)`` or ``None``."""

    label: str  # the topic, and the joints when the wanted joints come in several series
    columns: np.ndarray
    numbers: np.ndarray
    stamps: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None


def _joint_series(
    topic: str, states: Sequence[object], stamps: np.ndarray, wanted: Sequence[str]
) -> list[_JointSeries]:
    """Each wanted joint's series from the messages that carry it, as the live nodes take each
    joint's newest value from whichever message gave it (``hdb_collab.live.joint_states``): an arm's
    and a gripper's driver often publish on one topic apart, each its own joints.

    Joints carried by the same messages share a series: when every message carries every wanted
    joint there is one, of every message, as the reader had before. Raises ``ConversionError``
    naming a message that cannot be read (a joint named twice, values and names of different
    counts), a wanted joint no message carries, or one in fewer than 2 messages.
    """
    column = {name: j for j, name in enumerate(wanted)}
    carried = np.zeros((len(states), len(wanted)), dtype=bool)
    positions, velocities = np.zeros(carried.shape), np.zeros(carried.shape)
    with_velocity = np.ones(len(states), dtype=bool)
    for k, state in enumerate(states):
        present = [name for name in state.name if name in column]
        columns = [column[name] for name in present]
        try:
            positions[k, columns] = joint_values(state.name, state.position, present, f"{topic} position")
        except ConversionError as error:
            raise ConversionError(f"message {k} ({stamps[k] / NS:.9f} s): {error}") from None
        carried[k, columns] = True
        with_velocity[k] = len(state.velocity) == len(state.name)
        if with_velocity[k]:
            velocities[k, columns] = joint_values(state.name, state.velocity, present, f"{topic} velocity")
    missing = [name for j, name in enumerate(wanted) if not carried[:, j].any()]
    if missing:
        heard = list(dict.fromkeys(name for state in states for name in state.name))
        raise ConversionError(f"joint(s) {missing} missing from every message on {topic} (has {heard})")
    # A velocity the driver does not measure (none, or NaN) counts as none, as on the live side
    # (``JointReading.velocities``: none unless every joint's is finite). Then every joint of the bag
    # takes its velocity from differences of its positions (``resample``), never some joints or some
    # messages only: one demonstration's velocities are all measured or all differenced, not mixed.
    measured = bool(np.all(with_velocity[carried.any(axis=1)]) and np.all(np.isfinite(velocities[carried])))
    groups: dict[bytes, list[int]] = {}
    for j in range(len(wanted)):
        groups.setdefault(carried[:, j].tobytes(), []).append(j)
    series = []
    for columns in groups.values():
        rows, joints = np.flatnonzero(carried[:, columns[0]]), [wanted[j] for j in columns]
        if len(rows) < 2:
            raise ConversionError(f"joint(s) {joints} in {len(rows)} message(s) on {topic}, a demonstration needs 2")
        series.append(
            _JointSeries(
                label=topic if len(groups) == 1 else f"{topic} (joint(s) {joints})",
                columns=np.array(columns),
                numbers=rows,
                stamps=stamps[rows],
                positions=positions[np.ix_(rows, columns)],
                velocities=velocities[np.ix_(rows, columns)] if measured else None,
            )
        )
    return series


def _first_nonfinite(values: np.ndarray, numbers: np.ndarray | None = None) -> int | None:
    """The number of the first message (row of ``values``; ``numbers`` maps rows) with a NaN or infinite value."""
    rows = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if rows.size == 0:
        return None
    return int(rows[0] if numbers is None else numbers[rows[0]])


def read_demonstration(
    bag: str | Path,
    human_topic: str = "/human/pose",
    human_axes: Sequence[str] = ("x", "y"),
    robot_topic: str = "/joint_states",
    joint_names: Sequence[str] = (),
    max_uncovered_share: float = MAX_UNCOVERED_SHARE,
    max_stream_gap: float | None = None,
) -> RecordedDemonstration:
    """Read one demonstration bag; the robot's joints are matched by name and interpolated at the human stamps.

    ``joint_names`` empty: every joint the robot messages name, in the order first named. Each
    joint is read from the messages that carry it (an arm and a gripper may publish apart;
    ``_joint_series``), every check below applying to each joint's own stamps. Velocities are kept
    when every robot message has finite ones for every wanted joint it carries; otherwise (none, or
    NaN: not measured) they come from the positions. The two streams are aligned on the
    span both cover (``_covered_poses``): poses the robot's stamps do not cover are dropped, and
    more than ``max_uncovered_share`` of the poses' span dropped refuses the bag. Within that span,
    a gap between consecutive poses, or joint states around a pose kept, longer than
    ``max_stream_gap`` seconds (``None``: ``MAX_GAP_INTERVALS`` of that stream's median interval,
    ``MIN_GAP_BOUND`` at least) refuses the bag rather than be bridged by a straight line; a
    joint-state gap only grazing the first or last pose counts for what it does to that pose, and
    one the robot stood still across (equal ends) counts nothing (``_check_gaps``).
    Raises ``BagError`` naming the bag, topic and message for anything that is not a usable
    demonstration.
    """
    check_max_stream_gap(max_stream_gap)
    bag = Path(bag)
    axes = check_axes(human_axes)
    try:
        if not bag.exists():
            raise BagError(f"bag {bag} does not exist")
        if not is_bag(bag):
            raise BagError(f"bag {bag} is not a bag folder: no {METADATA}")
    except OSError as error:  # a folder the user may not look into (chmod 000): as ``_opened`` says it
        raise BagError(
            f"bag {bag}: cannot read {PurePath(error.filename or METADATA).name}: {_strerror(error)}"
        ) from None
    check_mcap_crcs(bag)
    messages = read_messages(bag, [human_topic, robot_topic])
    humans = [m for m in messages if m.topic == human_topic]
    robots = [m for m in messages if m.topic == robot_topic]
    for topic, found, expected in ((human_topic, humans, POSE), (robot_topic, robots, JOINT_STATE)):
        if found and found[0].msgtype != expected:
            raise BagError(f"bag {bag}: topic {topic} holds {found[0].msgtype}, expected {expected}")
        if len(found) < 2:
            raise BagError(f"bag {bag}: topic {topic} has {len(found)} message(s), a demonstration needs 2")
    poses = _decoded(bag, human_topic, humans)
    states = _decoded(bag, robot_topic, robots)
    frames = sorted({p.header.frame_id for p in poses})
    if len(frames) > 1:
        raise BagError(f"bag {bag}: the poses on {human_topic} are in several frames {frames}")
    heard = tuple(dict.fromkeys(name for state in states for name in state.name))  # in the order first named
    names = tuple(joint_names) or heard
    if not names:
        raise BagError(f"bag {bag}: no message on {robot_topic} names a joint; set joint_names")
    try:
        h_stamps = np.array([stamp_ns(p.header.stamp) for p in poses], dtype=np.int64)
        human = np.array([pose_position(p, axes) for p in poses])
        r_stamps = np.array([stamp_ns(s.header.stamp) for s in states], dtype=np.int64)
        series = _joint_series(robot_topic, states, r_stamps, names)
    except ConversionError as error:
        raise BagError(f"bag {bag}: {error}") from error
    robot_bad = [k for s in series if (k := _first_nonfinite(s.positions, s.numbers)) is not None]
    for topic, k in ((human_topic, _first_nonfinite(human)), (robot_topic, min(robot_bad, default=None))):
        if k is not None:
            raise BagError(f"bag {bag}: message {k} on {topic} has NaN or infinite values")
    _check_rising(bag, human_topic, h_stamps)
    for s in series:
        _check_rising(bag, s.label, s.stamps, s.numbers)
    covered = _covered_poses(bag, human_topic, robot_topic, h_stamps, [s.stamps for s in series], max_uncovered_share)
    span = (int(h_stamps[covered.start]), int(h_stamps[covered.stop - 1]))
    origin = int(min(h_stamps[0], r_stamps.min()))
    _check_gaps(bag, human_topic, h_stamps, span, origin, max_stream_gap)
    for s in series:
        _check_gaps(bag, s.label, s.stamps, span, origin, max_stream_gap, h_stamps[covered], s.positions, s.numbers)
    trimmed = (covered.start, len(h_stamps) - covered.stop)
    h_stamps, human = h_stamps[covered], human[covered]

    # Each joint interpolated at the poses from its own series' stamps.
    t = (h_stamps - h_stamps[0]).astype(float)
    robot = np.empty((len(h_stamps), len(names)))
    velocity = None if series[0].velocities is None else np.empty_like(robot)  # all series have them, or none
    for s in series:
        tr = (s.stamps - h_stamps[0]).astype(float)
        robot[:, s.columns] = np.stack([np.interp(t, tr, column) for column in s.positions.T], axis=1)
        if velocity is not None:
            velocity[:, s.columns] = np.stack([np.interp(t, tr, column) for column in s.velocities.T], axis=1)
    return RecordedDemonstration(
        name=bag.name,
        stamps=h_stamps,
        human=human,
        robot=robot,
        robot_velocities=velocity,
        human_axes=axes,
        joint_names=names,
        source=bag,
        frame_id=frames[0],
        all_joint_names=heard,
        trimmed=trimmed,
    )


def median_interval(recorded: Sequence[RecordedDemonstration]) -> float:
    """The median interval between human stamps over all demonstrations, in seconds."""
    return float(np.median(np.concatenate([np.diff(r.stamps) for r in recorded]))) / NS


def resample(recorded: RecordedDemonstration, period: float) -> Demonstration:
    """The demonstration on a grid of ``period`` from its first human stamp; velocities as in DESIGN.md 1.

    Interpolated linearly between the recorded stamps, which ``read_demonstration`` left without a
    gap longer than its bound.
    """
    t = (recorded.stamps - recorded.stamps[0]) / NS
    grid = np.arange(int(np.floor(t[-1] / period + 1e-3)) + 1) * period  # stamps are rounded to ns

    def on_grid(values: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(grid, t, column) for column in values.T], axis=1)

    human = state_vectors(on_grid(recorded.human), period)
    if recorded.robot_velocities is None:
        robot = state_vectors(on_grid(recorded.robot), period)
    else:
        robot = np.empty((grid.shape[0], 2 * len(recorded.joint_names)))
        robot[:, 0::2], robot[:, 1::2] = on_grid(recorded.robot), on_grid(recorded.robot_velocities)
    return Demonstration(
        recorded.name, human, robot, period, recorded.human_axes, recorded.joint_names, task=task_of(recorded.source)
    )


def task_of(bag: Path) -> str:
    """The task a demonstration bag shows: the name of the folder holding it (``bags/<task>/demo_00``).

    A model built from several such folders holds several tasks; the recogniser reports which one
    the person is doing.
    """
    return Path(bag).absolute().parent.name


@dataclass(frozen=True, eq=False)
class DemonstrationSet:
    """What a set of bags gave: the good demonstrations, every bad bag with the reason, the frame."""

    demonstrations: list[Demonstration]
    sources: dict[str, str]  # MCAP file -> SHA-256, of the good bags
    bad: dict[str, str]  # bag (as given or found) -> why it was refused
    frame_id: str
    period: float | None
    trimmed: dict[str, tuple[int, int]] = field(default_factory=dict)  # good bag -> poses dropped (start, end)

    def report(self) -> str:
        """Every bad bag on one line each."""
        return "\n".join(f"  {bag}: {reason}" for bag, reason in self.bad.items())


def _majority(values: Sequence[object]) -> object:
    """The most common value; ties go to the one seen first."""
    counts: dict[object, int] = {}
    for value in values:
        counts[value] = counts.get(value, 0) + 1
    return max(counts, key=lambda v: (counts[v], -list(counts).index(v)))


def read_demonstration_bags(
    bags: Iterable[str | Path],
    human_topic: str = "/human/pose",
    human_axes: Sequence[str] = ("x", "y"),
    robot_topic: str = "/joint_states",
    joint_names: Sequence[str] = (),
    sample_period: float | None = None,
    min_relative_duration: float = MIN_RELATIVE_DURATION,
    max_uncovered_share: float = MAX_UNCOVERED_SHARE,
    max_stream_gap: float | None = None,
) -> DemonstrationSet:
    """Read every bag, collecting every bad one with its reason instead of stopping at the first.

    Bags are refused for anything ``read_demonstration`` refuses, for poses in another frame or
    joints other than most bags have (``joint_names`` empty: the joints of most bags, matched by
    name in any order), and for lasting less than ``min_relative_duration`` of the median duration.
    Each bag's robot must cover all but ``max_uncovered_share`` of its poses' span, and neither stream
    may have a gap longer than ``max_stream_gap`` seconds within it (``None``: ``MAX_GAP_INTERVALS``
    times the stream's median interval, ``MIN_GAP_BOUND`` at least; ``read_demonstration``).
    """
    axes = check_axes(human_axes)
    check_max_stream_gap(max_stream_gap)
    folders, bad = find_bag_folders(bags)
    recorded: dict[Path, RecordedDemonstration] = {}
    for folder in folders:
        try:
            recorded[folder] = read_demonstration(
                folder, human_topic, axes, robot_topic, joint_names, max_uncovered_share, max_stream_gap
            )
        except BagError as error:
            bad[str(folder)] = str(error)
    if recorded and not joint_names:
        # The joints most bags have (as a set); bags naming them in another order are read in this one.
        wanted = _majority([frozenset(r.joint_names) for r in recorded.values()])
        names = next(r.joint_names for r in recorded.values() if frozenset(r.joint_names) == wanted)
        for folder, r in list(recorded.items()):
            if r.joint_names == names:
                continue
            try:
                recorded[folder] = read_demonstration(
                    folder, human_topic, axes, robot_topic, names, max_uncovered_share, max_stream_gap
                )
            except BagError as error:
                del recorded[folder]
                bad[str(folder)] = f"{error} (the other bags have joints {list(names)})"
    if recorded:
        frame = _majority([r.frame_id for r in recorded.values()])
        for folder, r in list(recorded.items()):
            if r.frame_id != frame:
                del recorded[folder]
                bad[str(folder)] = (
                    f"bag {folder}: the poses on {human_topic} are in frame {r.frame_id!r}, "
                    f"the other bags' in {frame!r}"
                )
    else:
        frame = ""
    if len(recorded) >= 2:
        median = float(np.median([r.duration for r in recorded.values()]))
        for folder, r in list(recorded.items()):
            if r.duration < min_relative_duration * median:
                del recorded[folder]
                bad[str(folder)] = (
                    f"bag {folder}: the demonstration lasts {r.duration:.3f} s, less than "
                    f"{min_relative_duration:.0%} of the bags' median {median:.3f} s (cut short?)"
                )
    good = list(recorded.values())
    period = None
    demos: list[Demonstration] = []
    used: list[RecordedDemonstration] = []
    if good:
        period = median_interval(good) if sample_period is None else float(sample_period)
        if not (np.isfinite(period) and period > 0):
            raise BagError(f"sample period must be positive, got {period}")
        for r in good:
            try:
                demos.append(resample(r, period))
                used.append(r)
            except DemonstrationError as error:
                bad[str(r.source)] = f"bag {r.source}: {error}"
    sources = {str(f): file_sha256(f) for r in used for f in mcap_files(Path(r.source))}
    trimmed = {str(r.source): r.trimmed for r in used if any(r.trimmed)}
    return DemonstrationSet(demos, sources, bad, frame, period, trimmed)


def demonstrations_from_bags(
    bags: Iterable[str | Path],
    human_topic: str = "/human/pose",
    human_axes: Sequence[str] = ("x", "y"),
    robot_topic: str = "/joint_states",
    joint_names: Sequence[str] = (),
    sample_period: float | None = None,
    *,
    min_relative_duration: float = MIN_RELATIVE_DURATION,
    max_uncovered_share: float = MAX_UNCOVERED_SHARE,
    max_stream_gap: float | None = None,
) -> tuple[list[Demonstration], dict[str, str]]:
    """One demonstration per bag, all resampled to ``sample_period`` (default: the median human interval).

    Every bag must be good by the limits of ``read_demonstration_bags``: a ``BagError`` lists every
    bad one. Returns the demonstrations and their sources (MCAP file -> SHA-256) for the model file.
    """
    found = read_demonstration_bags(
        bags,
        human_topic,
        human_axes,
        robot_topic,
        joint_names,
        sample_period,
        min_relative_duration,
        max_uncovered_share,
        max_stream_gap,
    )
    if found.bad:
        if len(found.bad) == 1:
            raise BagError(next(iter(found.bad.values())))
        raise BagError(f"{len(found.bad)} bad bags:\n{found.report()}")
    if not found.demonstrations:
        raise BagError("no demonstration bags given")
    return found.demonstrations, found.sources


def write_demonstration_bag(
    path: str | Path,
    demo: Demonstration,
    start_ns: int,
    *,
    human_topic: str = "/human/pose",
    robot_topic: str = "/joint_states",
    frame_id: str = "world",
) -> Path:
    """A bag of ``demo``: its human positions as poses and its robot joints as joint states, same stamps."""
    store = typestore()
    msgs = store.types
    Time, Header = msgs["builtin_interfaces/msg/Time"], msgs["std_msgs/msg/Header"]  # noqa: N806
    Point, Quaternion, Pose = (  # noqa: N806
        msgs["geometry_msgs/msg/Point"],
        msgs["geometry_msgs/msg/Quaternion"],
        msgs["geometry_msgs/msg/Pose"],
    )
    PoseStamped, JointState = msgs[POSE], msgs[JOINT_STATE]  # noqa: N806
    offsets = np.round(np.arange(len(demo)) * demo.period * NS).astype(np.int64)
    if not 0 <= start_ns <= start_ns + int(offsets[-1]) <= MAX_STAMP_NS:
        raise BagError(
            f"bag {path}: stamps from {start_ns} to {start_ns + int(offsets[-1])} ns do not fit a message header"
            f" (0 to {MAX_STAMP_NS} ns: int32 seconds since the epoch)"
        )
    stamps = start_ns + offsets
    axes = check_axes(demo.human_axes)
    robot_positions, robot_velocities = demo.robot[:, 0::2], demo.robot[:, 1::2]
    with BagWriter(path) as writer:
        writer.add_topic(Topic(human_topic, POSE, (make_qos(),)))
        writer.add_topic(Topic(robot_topic, JOINT_STATE, (make_qos(),)))
        for i, stamp in enumerate(stamps.tolist()):
            sec, nanosec = split_ns(stamp)
            header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id)
            xyz = dict.fromkeys(("x", "y", "z"), 0.0) | dict(zip(axes, demo.human_positions[i].tolist(), strict=True))
            pose = PoseStamped(header=header, pose=Pose(position=Point(**xyz), orientation=Quaternion(0, 0, 0, 1)))
            state = JointState(
                header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=""),
                name=list(demo.joint_names),
                position=robot_positions[i].astype(float),
                velocity=robot_velocities[i].astype(float),
                effort=np.zeros(0),
            )
            writer.write_message(human_topic, stamp, pose)
            writer.write_message(robot_topic, stamp, state)
    return Path(path)


# --- putting bag folders in place ---------------------------------------------------------------


@contextmanager
def staging_folder(target: str | Path) -> Iterator[Path]:
    """A new hidden folder beside ``target`` to write a bag, or a folder of bags, in before
    ``put_in_place`` renames it to ``target``. Removed with whatever is left in it however the block
    ends, so a failed or interrupted write leaves nothing that looks like a bag (and bag discovery
    passes over hidden folders); the folders made to hold it go again if they end up empty."""
    target = Path(target)
    made = [folder for folder in target.parents if not folder.exists()]  # the deepest first
    stage = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with held_signals():  # a stop as the stage is made raises once ``stage`` names it, for the removal
            stage = _unused_sibling(target, "tmp", Path.mkdir)
        yield stage
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        remove_empty(made)  # those holding ``target`` now are not empty


def put_in_place(source: str | Path, target: str | Path, *, replace: bool = False) -> None:
    """Rename ``source`` (a bag folder, a folder of them or a file) to ``target``, on one file system.

    An existing ``target`` is a ``BagError`` unless ``replace``: then it is put aside, ``source``
    takes its place and it is removed (kept, if the rename fails). SIGINT and SIGTERM wait until this
    is done: between the two renames ``target`` is missing.
    """
    source, target = Path(source), Path(target)
    with held_signals():
        if not (target.exists() or target.is_symlink()):
            os.rename(source, target)
            return
        if not replace:
            raise BagError(f"{target} exists")
        if not (source.is_dir() or target.is_dir()):
            os.replace(source, target)  # a file over a file: at once
            return
        old = _unused_sibling(target, "old", os.rename, target)
        try:
            os.rename(source, target)
        except BaseException:
            os.rename(old, target)
            raise
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)


def _unused_sibling(target: Path, suffix: str, make, *arguments: object) -> Path:
    """``.<name>.<random>.<suffix>`` beside ``target``, made by ``make(*arguments, path)``."""
    for _ in range(100):
        sibling = target.with_name(f".{target.name}.{secrets.token_hex(4)}.{suffix}")
        if not (sibling.exists() or sibling.is_symlink()):
            try:
                make(*arguments, sibling)
                return sibling
            except FileExistsError:
                pass
    raise BagError(f"no unused name beside {target}")
