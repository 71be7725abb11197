"""rosbag2 (MCAP) bags with ``rosbags``: raw reading and writing, and demonstrations from bags.

A demonstration bag holds the human on a ``geometry_msgs/PoseStamped`` topic and the robot on a
``sensor_msgs/JointState`` topic. Each bag becomes one demonstration: the robot's joints (matched
by name) are interpolated at the human stamps, then both are resampled to one period. Bags are
written as ``ros2 bag`` of Jazzy writes them: metadata version 9, offered QoS per topic, zstd
chunks in the MCAP file.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from hdb_collab.core.demonstrations import Demonstration, DemonstrationError, state_vectors
from hdb_collab.core.model_file import file_sha256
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


def bag_folders(paths: Iterable[str | Path]) -> list[Path]:
    """Each path is a bag folder, or a folder whose sub-folders are bags (taken in name order)."""
    bags: list[Path] = []
    for entry in paths:
        path = Path(entry)
        if is_bag(path):
            bags.append(path)
        elif path.is_dir() and (inner := sorted(p for p in path.iterdir() if is_bag(p))):
            bags.extend(inner)
        else:
            raise BagError(f"{path} is neither a bag folder (with {METADATA}) nor a folder of bag folders")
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


class _open:
    """``Reader`` as a context manager turning its errors into ``BagError``."""

    def __init__(self, bag: str | Path) -> None:
        self.bag = Path(bag)

    def __enter__(self) -> Reader:
        try:
            self.reader = Reader(self.bag)
            self.reader.open()
        except (ReaderError, FileNotFoundError, OSError, KeyError, ValueError) as error:
            raise BagError(f"cannot open bag {self.bag}: {error}") from error
        return self.reader

    def __exit__(self, *exc: object) -> None:
        self.reader.close()


def _topic_of(connection: Connection) -> Topic:
    offered = getattr(connection.ext, "offered_qos_profiles", [])
    return Topic(connection.topic, connection.msgtype, tuple(offered))


class BagWriter:
    """Writes an MCAP bag (metadata version 9); topics are added before their first message."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._writer = Writer(self.path, version=VERSION, storage_plugin=StoragePlugin.MCAP)
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except WriterError as error:
            raise BagError(f"cannot write bag {self.path}: {error}") from error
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


def read_demonstration(
    bag: str | Path,
    human_topic: str = "/human/pose",
    human_axes: Sequence[str] = ("x", "y"),
    robot_topic: str = "/joint_states",
    joint_names: Sequence[str] = (),
) -> RecordedDemonstration:
    """Read one demonstration bag; the robot's joints are interpolated at the human stamps.

    ``joint_names`` empty: the joints of the first robot message, in its order. Velocities are
    kept when every robot message has them for every joint.
    """
    bag = Path(bag)
    axes = check_axes(human_axes)
    messages = read_messages(bag, [human_topic, robot_topic])
    humans = [m for m in messages if m.topic == human_topic]
    robots = [m for m in messages if m.topic == robot_topic]
    for topic, found, expected in ((human_topic, humans, POSE), (robot_topic, robots, JOINT_STATE)):
        if len(found) < 2:
            raise BagError(f"bag {bag}: topic {topic} has {len(found)} message(s), a demonstration needs 2")
        if found[0].msgtype != expected:
            raise BagError(f"bag {bag}: topic {topic} holds {found[0].msgtype}, expected {expected}")
    poses = [m.decode() for m in humans]
    states = [m.decode() for m in robots]
    names = tuple(joint_names) or tuple(states[0].name)
    try:
        h_stamps = np.array([stamp_ns(p.header.stamp) for p in poses], dtype=np.int64)
        human = np.array([pose_position(p, axes) for p in poses])
        r_stamps = np.array([stamp_ns(s.header.stamp) for s in states], dtype=np.int64)
        robot = np.array([joint_values(s.name, s.position, names, f"{robot_topic} position") for s in states])
        with_velocity = all(len(s.velocity) == len(s.name) for s in states)
        velocity = (
            np.array([joint_values(s.name, s.velocity, names, f"{robot_topic} velocity") for s in states])
            if with_velocity
            else None
        )
    except ConversionError as error:
        raise BagError(f"bag {bag}: {error}") from error
    for topic, stamps in ((human_topic, h_stamps), (robot_topic, r_stamps)):
        if np.any(np.diff(stamps) <= 0):
            raise BagError(f"bag {bag}: header stamps on {topic} do not rise strictly")
    if h_stamps[0] < r_stamps[0] or h_stamps[-1] > r_stamps[-1]:
        raise BagError(f"bag {bag}: the robot on {robot_topic} does not cover the time span of {human_topic}")

    def at_human(values: np.ndarray) -> np.ndarray:
        t, tr = (h_stamps - h_stamps[0]).astype(float), (r_stamps - h_stamps[0]).astype(float)
        return np.stack([np.interp(t, tr, column) for column in values.T], axis=1)

    return RecordedDemonstration(
        name=bag.name,
        stamps=h_stamps,
        human=human,
        robot=at_human(robot),
        robot_velocities=None if velocity is None else at_human(velocity),
        human_axes=axes,
        joint_names=names,
        source=bag,
    )


def median_interval(recorded: Sequence[RecordedDemonstration]) -> float:
    """The median interval between human stamps over all demonstrations, in seconds."""
    return float(np.median(np.concatenate([np.diff(r.stamps) for r in recorded]))) / NS


def resample(recorded: RecordedDemonstration, period: float) -> Demonstration:
    """The demonstration on a grid of ``period`` from its first human stamp; velocities as in DESIGN.md 1."""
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
    return Demonstration(recorded.name, human, robot, period, recorded.human_axes, recorded.joint_names)


def demonstrations_from_bags(
    bags: Iterable[str | Path],
    human_topic: str = "/human/pose",
    human_axes: Sequence[str] = ("x", "y"),
    robot_topic: str = "/joint_states",
    joint_names: Sequence[str] = (),
    sample_period: float | None = None,
) -> tuple[list[Demonstration], dict[str, str]]:
    """One demonstration per bag, all resampled to ``sample_period`` (default: the median human interval).

    Returns the demonstrations and their sources (MCAP file -> SHA-256) for the model file.
    """
    folders = bag_folders(bags)
    if not folders:
        raise BagError("no demonstration bags given")
    recorded = [read_demonstration(bag, human_topic, human_axes, robot_topic, joint_names) for bag in folders]
    names = {r.joint_names for r in recorded}
    if len(names) > 1:
        raise BagError(f"the bags name different joints {sorted(names)}; set joint_names")
    period = median_interval(recorded) if sample_period is None else float(sample_period)
    if not (np.isfinite(period) and period > 0):
        raise BagError(f"sample period must be positive, got {period}")
    try:
        demos = [resample(r, period) for r in recorded]
    except DemonstrationError as error:
        raise BagError(str(error)) from error
    sources = {str(f): file_sha256(f) for bag in folders for f in sorted(bag.glob("*.mcap"))}
    return demos, sources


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
    stamps = start_ns + np.round(np.arange(len(demo)) * demo.period * NS).astype(np.int64)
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
