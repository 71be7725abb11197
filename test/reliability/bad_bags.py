"""Bad demonstration bags made from a good one: each kind a real bag folder on disk, with the reason expected.

Every maker takes a good bag and a destination folder and writes the damaged copy there.
``BAD_BAGS`` maps a name to (maker, regex the builder's reason must match).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from hdb_collab.bags import BagWriter, Topic, make_qos, read_messages, typestore
from hdb_collab.live.conversions import split_ns, stamp_ns

HUMAN, ROBOT = "/human/pose", "/joint_states"


def rewrite(good: Path, out: Path, change: Callable[[list[tuple[str, str, int, object]]], list]) -> Path:
    """Copy ``good`` to ``out``, its decoded messages ``(topic, msgtype, timestamp, message)`` through ``change``."""
    records = [(m.topic, m.msgtype, m.timestamp, m.decode()) for m in read_messages(good)]
    records = change(records)
    with BagWriter(out) as writer:
        for topic, msgtype, _, _ in records:
            if not writer.has_topic(topic):
                writer.add_topic(Topic(topic, msgtype, (make_qos(),)))
        for topic, _, timestamp, message in records:
            writer.write_message(topic, timestamp, message)
    return out


def only(topic: str) -> Callable:
    return lambda records: [r for r in records if r[0] == topic]


def first_of_each(records: list) -> list:
    seen, kept = set(), []
    for record in records:
        if record[0] not in seen:
            seen.add(record[0])
            kept.append(record)
    return kept


def set_stamp(message: object, ns: int) -> None:
    sec, nanosec = split_ns(ns)
    message.header.stamp = type(message.header.stamp)(sec=sec, nanosec=nanosec)


def swap_two_stamps(records: list) -> list:
    poses = [r for r in records if r[0] == HUMAN]
    a, b = poses[40][3], poses[41][3]
    sa, sb = stamp_ns(a.header.stamp), stamp_ns(b.header.stamp)
    set_stamp(a, sb)
    set_stamp(b, sa)
    return records


def repeat_a_stamp(records: list) -> list:
    poses = [r for r in records if r[0] == HUMAN]
    set_stamp(poses[61][3], stamp_ns(poses[60][3].header.stamp))
    return records


def point_on_the_human_topic(records: list) -> list:
    point_stamped = typestore().types["geometry_msgs/msg/PointStamped"]
    changed = []
    for topic, msgtype, timestamp, message in records:
        if topic == HUMAN:
            message, msgtype = (
                point_stamped(header=message.header, point=message.pose.position),
                point_stamped.__msgtype__,
            )
        changed.append((topic, msgtype, timestamp, message))
    return changed


def drop_joint_2(records: list) -> list:
    for topic, _, _, message in records:
        if topic == ROBOT:
            message.name, message.position, message.velocity = ["joint_1"], message.position[:1], message.velocity[:1]
    return records


def reverse_joints(records: list) -> list:
    for topic, _, _, message in records:
        if topic == ROBOT:
            message.name = message.name[::-1]
            message.position, message.velocity = message.position[::-1].copy(), message.velocity[::-1].copy()
    return records


def cut_short(records: list) -> list:
    return records[: 2 * (len(records) // 24)]  # poses and joint states come in pairs


def robot_starts_late(records: list) -> list:
    """The joint states of the first 30 % of the bag gone: the robot's recorder started late."""
    robots = [r for r in records if r[0] == ROBOT]
    late = set(map(id, robots[: 3 * len(robots) // 10]))
    return [r for r in records if id(r) not in late]


def dropout(topic: str, after: float = 2.0, before: float = 4.0) -> Callable:
    """The messages on ``topic`` stamped between ``after`` and ``before`` s from the first stamp gone:
    a tracker dropout (poses) or a stalled recorder (joint states) in the middle of the bag."""

    def change(records: list) -> list:
        first = min(stamp_ns(r[3].header.stamp) for r in records)
        return [r for r in records if r[0] != topic or not after < (stamp_ns(r[3].header.stamp) - first) / 1e9 < before]

    return change


def in_frame(frame: str) -> Callable:
    def change(records: list) -> list:
        for topic, _, _, message in records:
            if topic == HUMAN:
                message.header.frame_id = frame
        return records

    return change


def mcap_of(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def copied(good: Path, out: Path) -> Path:
    shutil.copytree(good, out)
    mcap = mcap_of(out)
    mcap.rename(out / f"{out.name}.mcap")
    metadata = out / "metadata.yaml"
    metadata.write_text(metadata.read_text().replace(mcap.name, f"{out.name}.mcap"))
    return out


def truncated(good: Path, out: Path) -> Path:
    copied(good, out)
    data = mcap_of(out).read_bytes()
    mcap_of(out).write_bytes(data[: len(data) // 2])
    return out


def corrupted_chunk(good: Path, out: Path) -> Path:
    """The compressed chunk's zstd frame header garbled: the chunk cannot be decompressed."""
    copied(good, out)
    data = bytearray(mcap_of(out).read_bytes())
    start = data.index(b"\x28\xb5\x2f\xfd")  # zstd frame magic
    for k in range(start + 4, start + 12):
        data[k] ^= 0xA5
    mcap_of(out).write_bytes(bytes(data))
    return out


def garbled(good: Path, out: Path) -> Path:
    """64 bytes in the middle of the compressed data garbled (no CRC in rosbags' MCAP: read as garbage)."""
    copied(good, out)
    data = bytearray(mcap_of(out).read_bytes())
    for k in range(len(data) // 3, len(data) // 3 + 64):
        data[k] ^= 0xA5
    mcap_of(out).write_bytes(bytes(data))
    return out


def without_mcap(good: Path, out: Path) -> Path:
    copied(good, out)
    mcap_of(out).unlink()
    return out


def without_metadata(good: Path, out: Path) -> Path:
    copied(good, out)
    (out / "metadata.yaml").unlink()
    return out


def by_rewrite(change: Callable) -> Callable[[Path, Path], Path]:
    return lambda good, out: rewrite(good, out, change)


BAD_BAGS: dict[str, tuple[Callable[[Path, Path], Path], str]] = {
    "missing MCAP file": (without_mcap, r"metadata.yaml lists .*\.mcap, which does not exist"),
    "no metadata.yaml": (without_metadata, r"has MCAP files but no metadata.yaml"),
    "no human topic": (by_rewrite(only(ROBOT)), r"no topic \['/human/pose'\]"),
    "no robot topic": (by_rewrite(only(HUMAN)), r"no topic \['/joint_states'\]"),
    "wrong message type": (by_rewrite(point_on_the_human_topic), r"holds geometry_msgs/msg/PointStamped, expected"),
    "truncated MCAP": (truncated, r"MCAP file .* is truncated or corrupt"),
    "corrupt MCAP chunk": (corrupted_chunk, r"truncated or corrupt"),
    # Garbage where messages were: refused for what the garbage breaks (stamps, values or decoding).
    "garbled MCAP data": (garbled, r"truncated or corrupt|out of order|NaN or infinite|cannot be decoded"),
    "a single message": (by_rewrite(first_of_each), r"has 1 message\(s\), a demonstration needs 2"),
    "stamps out of order": (by_rewrite(swap_two_stamps), r"out of order or repeated: message 41 .* stamped earlier"),
    "stamps repeated": (by_rewrite(repeat_a_stamp), r"out of order or repeated: message 61 .* repeats the stamp"),
    "robot joint missing": (by_rewrite(drop_joint_2), r"joint\(s\) \['joint_2'\] missing"),
    "far shorter than the others": (by_rewrite(cut_short), r"lasts .* less than 25% of the bags' median"),
    "robot covers too little": (
        by_rewrite(robot_starts_late),
        r"the robot on /joint_states \(.* s\) does not cover \d+\.\d% of the time span of /human/pose \(.* s\), "
        r"more than the 10\.0%",
    ),
    "poses in another frame": (by_rewrite(in_frame("camera")), r"in frame 'camera', the other bags' in 'world'"),
    "a gap in the poses": (
        by_rewrite(dropout(HUMAN)),
        r"/human/pose has a gap of 2\.0\d\d s between messages \d+ and \d+, [12]\.\d{3}-4\.\d{3} s after the bag's "
        r"first stamp, longer than the bound of 0\.150 s "
        r"\(the floor of 0\.15 s; 10 x its median interval 0\.0059 s is less\)",
    ),
    "a gap in the joint states": (
        by_rewrite(dropout(ROBOT)),
        r"/joint_states has a gap of 2\.0\d\d s between messages \d+ and \d+, [12]\.\d{3}-4\.\d{3} s after",
    ),
}
# Not bad, though unusual: read correctly, by name.
REORDERED = by_rewrite(reverse_joints)
