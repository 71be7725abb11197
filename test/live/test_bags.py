import os
import re
import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from hdb_collab import bags
from hdb_collab.bags import BagError, BagWriter, Topic, make_qos
from hdb_collab.core.model_file import file_sha256
from hdb_collab.core.stop_signals import Interrupted, stop_on_signals
from test.conftest import synthetic_demos, write_damaged_crc_bag

START = 1_700_000_000 * 10**9


@pytest.fixture(scope="module")
def demo_bags(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bags")
    demos = synthetic_demos(n_demos=3)
    for i, demo in enumerate(demos):
        bags.write_demonstration_bag(folder / f"demo_{i}", demo, START + i * 100 * 10**9)
    return folder, demos


def test_demonstration_bags_read_back_as_the_demonstrations(demo_bags):
    folder, demos = demo_bags
    read, sources = bags.demonstrations_from_bags([folder])
    assert [d.name for d in read] == ["demo_0", "demo_1", "demo_2"]
    for got, want in zip(read, demos, strict=True):
        assert got.period == pytest.approx(want.period, rel=1e-6)
        assert got.joint_names == want.joint_names and got.human_axes == want.human_axes
        np.testing.assert_allclose(got.human, want.human, atol=1e-4)
        np.testing.assert_allclose(got.robot, want.robot, atol=1e-9)  # velocities come from the bag
    assert sources == {str(p): file_sha256(p) for p in sorted(folder.glob("*/*.mcap"))}


def test_robot_joints_are_matched_by_name_and_interpolated_at_the_human_stamps(tmp_path):
    store = bags.typestore().types
    Time, Header = store["builtin_interfaces/msg/Time"], store["std_msgs/msg/Header"]  # noqa: N806
    JointState = store[bags.JOINT_STATE]  # noqa: N806
    demo = synthetic_demos(n_demos=1)[0]
    path = bags.write_demonstration_bag(tmp_path / "human", demo, START)
    poses = bags.read_messages(path, ["/human/pose"])
    with BagWriter(tmp_path / "mixed") as writer:
        writer.add_topic(Topic("/human/pose", bags.POSE, (make_qos(reliable=False),)))
        writer.add_topic(Topic("/joint_states", bags.JOINT_STATE, (make_qos(),)))
        for message in poses:
            writer.write(message.topic, message.timestamp, message.data)
        # The robot at 3x the period, joints in the other order, one extra joint, no velocities.
        for k in range(0, len(demo) + 3, 3):
            t = START + round(k * demo.period * 1e9)
            j1, j2 = 0.5 * k, -k
            header = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            state = JointState(header, ["extra", "j2", "j1"], np.array([9.0, j2, j1]), np.zeros(0), np.zeros(0))
            writer.write_message("/joint_states", t, state)
    (read,), _ = bags.demonstrations_from_bags([tmp_path / "mixed"], joint_names=["j1", "j2"])
    k = np.arange(len(demo))
    np.testing.assert_allclose(read.robot_positions, np.stack([0.5 * k, -k], axis=1), atol=1e-6)
    np.testing.assert_allclose(read.human_positions, demo.human_positions, atol=1e-9)
    assert [t.offered_qos[0].reliability.name for t in bags.read_topics(tmp_path / "mixed")] == [
        "BEST_EFFORT",
        "RELIABLE",
    ]


def test_a_folder_of_task_folders_gives_every_task_s_bags(demo_bags, tmp_path):
    """``demonstrations:=[bags/handover]`` was refused (neither a bag nor a folder of bags): the
    bags of a folder of task folders are each task's, in name order."""
    folder, demos = demo_bags
    for task, picked in (("reach", [0, 2]), ("place", [1])):
        for i in picked:
            bags.write_demonstration_bag(tmp_path / "tasks" / task / f"demo_{i}", demos[i], START + i * 100 * 10**9)
    (tmp_path / "tasks" / "notes.txt").write_text("not a bag")
    (tmp_path / "tasks" / "place" / "broken").mkdir()
    (tmp_path / "tasks" / "place" / "broken" / "broken.mcap").write_bytes(b"")
    found, bad = bags.find_bag_folders([tmp_path / "tasks"])
    assert [(b.parent.name, b.name) for b in found] == [("place", "demo_1"), ("reach", "demo_0"), ("reach", "demo_2")]
    assert list(bad.values()) == [f"bag {tmp_path / 'tasks' / 'place' / 'broken'} has MCAP files but no metadata.yaml"]
    (tmp_path / "tasks" / "place" / "broken" / "broken.mcap").unlink()
    read, _ = bags.demonstrations_from_bags([tmp_path / "tasks"])
    assert [(d.task, d.name) for d in read] == [("place", "demo_1"), ("reach", "demo_0"), ("reach", "demo_2")]


def test_a_task_folder_without_bags_beside_tasks_with_bags_is_reported_not_skipped(demo_bags, tmp_path):
    """A task folder with no bag folder directly inside was skipped silently: the model was built
    without that task and nothing said so."""
    folder, demos = demo_bags
    tasks = tmp_path / "tasks"
    bags.write_demonstration_bag(tasks / "reach" / "demo_0", demos[0], START)
    bags.write_demonstration_bag(tasks / "reach" / "demo_1", demos[1], START + 100 * 10**9)
    bags.write_demonstration_bag(tasks / "place" / "monday" / "demo_2", demos[2], START)  # one level deeper
    for killed in ("demo_3", "demo_4"):  # a recorder killed before it wrote metadata.yaml
        (tasks / "wave" / killed).mkdir(parents=True)
        (tasks / "wave" / killed / f"{killed}_0.mcap").write_bytes(b"")
    (tasks / "empty").mkdir()
    found, bad = bags.find_bag_folders([tasks])
    assert [(b.parent.name, b.name) for b in found] == [("reach", "demo_0"), ("reach", "demo_1")]
    left_out = "has no bag folder (with metadata.yaml) directly inside, so its task is left out"
    assert bad == {
        str(tasks / "empty"): f"task folder {tasks / 'empty'} {left_out}",
        str(tasks / "place"): f"task folder {tasks / 'place'} {left_out}: bag folders one level deeper, in monday",
        str(tasks / "wave"): f"task folder {tasks / 'wave'} {left_out}: 2 sub-folder(s) with MCAP files but no "
        "metadata.yaml (demo_3, demo_4)",
        str(tasks / "wave" / "demo_3"): f"bag {tasks / 'wave' / 'demo_3'} has MCAP files but no metadata.yaml",
        str(tasks / "wave" / "demo_4"): f"bag {tasks / 'wave' / 'demo_4'} has MCAP files but no metadata.yaml",
    }
    found = bags.read_demonstration_bags([tasks])  # what the builder reports and builds from
    assert [d.name for d in found.demonstrations] == ["demo_0", "demo_1"] and found.bad == bad
    with pytest.raises(BagError, match="5 bad bags"):
        bags.demonstrations_from_bags([tasks])


def test_a_given_sample_period_resamples_every_demonstration(demo_bags):
    folder, demos = demo_bags
    read, _ = bags.demonstrations_from_bags([folder / "demo_1"], sample_period=0.02)
    assert read[0].period == 0.02
    assert read[0].duration == pytest.approx(demos[1].duration, abs=0.02)
    np.testing.assert_allclose(read[0].human_positions, demos[1].human_positions[::2], atol=1e-9)


def test_bad_bags_are_named(demo_bags, tmp_path):
    folder, _ = demo_bags
    with pytest.raises(BagError, match="nothing does not exist"):
        bags.demonstrations_from_bags([tmp_path / "nothing"])
    with pytest.raises(BagError, match="neither a bag folder"):
        bags.demonstrations_from_bags([tmp_path])
    with pytest.raises(BagError, match=r"no topic \['/person'\]"):
        bags.demonstrations_from_bags([folder / "demo_0"], human_topic="/person")
    with pytest.raises(BagError, match=r"\['j9'\] missing"):
        bags.demonstrations_from_bags([folder / "demo_0"], joint_names=["j9"])
    with pytest.raises(BagError, match="holds geometry_msgs/msg/PoseStamped"):
        bags.demonstrations_from_bags([folder / "demo_0"], robot_topic="/human/pose")


def test_bags_are_version_9_mcap_that_the_mcap_library_reads(demo_bags):
    folder, demos = demo_bags
    metadata = (folder / "demo_0" / "metadata.yaml").read_text()
    assert "version: 9" in metadata and "storage_identifier: mcap" in metadata
    with open(folder / "demo_0" / "demo_0.mcap", "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        topics = sorted(channel.topic for channel in summary.channels.values())
        count = sum(1 for _ in reader.iter_messages())
    assert topics == ["/human/pose", "/joint_states"]
    assert count == 2 * len(demos[0])


def test_restamping_moves_header_stamps_only(demo_bags):
    folder, _ = demo_bags
    message = bags.read_messages(folder / "demo_0", ["/human/pose"])[3]
    moved = bags.BagMessage(message.topic, message.msgtype, message.timestamp, bags.restamp(message, 2_500_000_001))
    before, after = message.decode(), moved.decode()
    assert bags.stamp_ns(after.header.stamp) - bags.stamp_ns(before.header.stamp) == 2_500_000_001
    assert after.pose == before.pose
    assert bags.restamp(message, 0) is message.data


def test_mcap_crcs_are_checked_where_the_writer_stored_them(tmp_path):
    bags.check_mcap_crcs(write_damaged_crc_bag(tmp_path / "good", damaged=False))
    with pytest.raises(BagError, match="data.mcap is truncated or corrupt"):
        bags.check_mcap_crcs(write_damaged_crc_bag(tmp_path / "bag"))


def _chunks(mcap: Path) -> list:
    """The chunk records of the MCAP file ``mcap``, in file order."""
    from mcap.stream_reader import StreamReader

    with open(mcap, "rb") as handle:
        return [r for r in StreamReader(handle, emit_chunks=True).records if type(r).__name__ == "Chunk"]


def test_a_bit_flipped_in_a_chunk_of_a_bag_we_write_is_refused_not_read_as_other_values(tmp_path):
    """rosbags stores no chunk CRC: before the zstd frames carried their checksum, 187 of 400 random
    flips in this bag's chunk were read as other poses and joints, without a word."""
    bag = bags.write_demonstration_bag(tmp_path / "bag", synthetic_demos(n_demos=1)[0], START)
    good = (bag / "bag.mcap").read_bytes()
    (chunk,) = _chunks(bag / "bag.mcap")
    start = good.index(chunk.data)
    for at in range(start, start + len(chunk.data), len(chunk.data) // 50):  # 51 flips, over the whole chunk
        damaged = bytearray(good)
        damaged[at] ^= 0x10
        (bag / "bag.mcap").write_bytes(bytes(damaged))
        with pytest.raises(BagError, match="bag.mcap is truncated or corrupt"):
            bags.read_demonstration(bag)


def test_every_committed_bag_has_its_chunks_checksummed():
    """Written with checksummed zstd frames (rewritten so, the messages byte for byte the same), so a
    damaged chunk of the bundled bags is refused as in the test above."""
    files = sorted(Path(__file__).parents[2].joinpath("bags").rglob("*.mcap"))
    assert len(files) == 86
    for mcap in files:
        chunks = _chunks(mcap)
        assert chunks, mcap
        for chunk in chunks:
            # a zstd frame: magic, then the frame header descriptor, whose bit 2 is the content checksum flag
            assert chunk.compression == "zstd" and chunk.data[:4] == b"\x28\xb5\x2f\xfd", mcap
            assert chunk.data[4] & 0x04, f"{mcap}: a chunk without its checksum"


def write_offset_bag(path, demo, start: int, robot_from: int, robot_to: int, robot_period: int = 2_000_000):
    """``demo``'s poses at its own stamps and its joints every ``robot_period`` ns, from ``robot_from``
    to ``robot_to`` ns (relative to the first and the last pose): two streams that do not line up."""
    store = bags.typestore().types
    Time, Header = store["builtin_interfaces/msg/Time"], store["std_msgs/msg/Header"]  # noqa: N806
    JointState = store[bags.JOINT_STATE]  # noqa: N806
    with tempfile.TemporaryDirectory() as folder:
        human = bags.read_messages(bags.write_demonstration_bag(Path(folder) / "poses", demo, start), ["/human/pose"])
    last = start + round((len(demo) - 1) * demo.period * 1e9)
    robot_stamps = np.arange(start + robot_from, last + robot_to, robot_period)
    robot_stamps = np.append(robot_stamps, last + robot_to)  # the last one exactly there
    t = (robot_stamps - start) / 1e9
    demo_t = np.arange(len(demo)) * demo.period
    joints = np.stack([np.interp(t, demo_t, c) for c in demo.robot_positions.T], axis=1)
    with BagWriter(path) as writer:
        writer.add_topic(Topic("/human/pose", bags.POSE, (make_qos(),)))
        writer.add_topic(Topic("/joint_states", bags.JOINT_STATE, (make_qos(),)))
        for message in human:
            writer.write(message.topic, message.timestamp, message.data)
        for stamp, values in zip(robot_stamps.tolist(), joints, strict=True):
            header = Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="")
            state = JointState(header, list(demo.joint_names), values.astype(float), np.zeros(0), np.zeros(0))
            writer.write_message("/joint_states", stamp, state)
    return path


def test_streams_that_do_not_line_up_load_on_the_span_both_cover(tmp_path):
    # joint_states at 500 Hz starting 1 ms after the first pose and running 3 ms longer (a reviewer's
    # reproduction: every such bag was refused), and the other way round (robot first, ending first).
    demos = synthetic_demos(n_demos=4)
    offsets = [(1_000_000, 3_000_000), (-5_000_000, -1_000_000), (1_500_000, -1_999_999), (-7, 7)]
    for i, (demo, (robot_from, robot_to)) in enumerate(zip(demos, offsets, strict=True)):
        write_offset_bag(tmp_path / "task" / f"demo_{i}", demo, START + i * 100 * 10**9, robot_from, robot_to)
    found = bags.read_demonstration_bags([tmp_path / "task"])
    assert found.bad == {} and found.trimmed == {}
    for got, want in zip(found.demonstrations, demos, strict=True):
        assert len(got) == len(want)
        np.testing.assert_allclose(got.human_positions, want.human_positions, atol=1e-9)
        # The robot held for at most one of its periods at an edge: off by what it moves in 2 ms.
        np.testing.assert_allclose(got.robot_positions, want.robot_positions, atol=2e-3)


def test_poses_the_robot_does_not_cover_are_dropped(tmp_path):
    demo = synthetic_demos(n_demos=1)[0]
    # The robot starts 45 ms after the first pose (poses every 10 ms) and stops 25 ms before the last.
    bag = write_offset_bag(tmp_path / "late", demo, START, 45_000_000, -25_000_000)
    recorded = bags.read_demonstration(bag)
    assert recorded.trimmed == (5, 3)  # the poses at 0-40 ms and the last three: more than 2 ms uncovered
    assert recorded.stamps[0] == START + 50_000_000
    (read,), _ = bags.demonstrations_from_bags([bag])
    assert len(read) == len(demo) - 8
    assert bags.read_demonstration_bags([bag]).trimmed == {str(bag): (5, 3)}  # what the builder logs
    np.testing.assert_allclose(read.human_positions, demo.human_positions[5:-3], atol=1e-9)
    np.testing.assert_allclose(read.robot_positions, demo.robot_positions[5:-3], atol=1e-4)  # robot at odd ms


def test_a_robot_covering_too_little_of_the_poses_is_refused(tmp_path):
    demo = synthetic_demos(n_demos=1)[0]
    span = round((len(demo) - 1) * demo.period * 1e9)
    late = write_offset_bag(tmp_path / "late", demo, START, span // 5, 0)
    names = r"bag .*late: the robot on /joint_states \(1700000000\.\d{3}-.* s\) does not cover "
    with pytest.raises(BagError, match=names):
        bags.read_demonstration(late)
    with pytest.raises(BagError, match=r"cover 20\.0% of the time span of /human/pose .*more than the 10\.0%"):
        bags.read_demonstration(late)
    bags.read_demonstration(late, max_uncovered_share=0.25)  # the limit is a parameter
    after = write_offset_bag(tmp_path / "after", demo, START, span + 10**9, span + 2 * 10**9)  # no overlap at all
    with pytest.raises(BagError, match=r"does not cover 100\.0% of the time span"):
        bags.read_demonstration(after)
    good = write_offset_bag(tmp_path / "good", demo, START, 1_000_000, 0)
    found = bags.read_demonstration_bags([good, late])
    assert [d.name for d in found.demonstrations] == ["good"]
    assert list(found.bad) == [str(late)] and "does not cover 20.0%" in found.bad[str(late)]


@settings(max_examples=25, deadline=None, database=None, phases=[Phase.generate])
@given(
    robot_period=st.sampled_from([1_000_000, 2_000_000, 5_000_000, 20_000_000]),
    start=st.floats(-1.0, 1.0),
    end=st.floats(-1.0, 1.0),
    late=st.floats(0.0, 0.08),
)
def test_offsets_within_the_tolerance_keep_every_pose_and_beyond_it_lose_only_the_uncovered_span(
    robot_period, start, end, late
):
    demo = synthetic_demos(n_demos=1)[0]
    span = round((len(demo) - 1) * demo.period * 1e9)
    with tempfile.TemporaryDirectory() as folder:
        # Within one robot period at either edge: every pose kept, the same length.
        bag = write_offset_bag(
            Path(folder) / "near", demo, START, round(start * robot_period), round(end * robot_period), robot_period
        )
        (read,), _ = bags.demonstrations_from_bags([bag])
        assert len(read) == len(demo)
        # The robot starting up to 8 % of the span late: the demonstration is the span both cover.
        offset = round(late * span) + robot_period
        bag = write_offset_bag(Path(folder) / "late", demo, START, offset, 0, robot_period)
        (read,), _ = bags.demonstrations_from_bags([bag])
        covered = (span - offset + robot_period) / 1e9
        assert abs(len(read) - (covered / demo.period + 1)) <= 1


def without(bag: Path, out: Path, topic: str, after: int, before: int) -> Path:
    """``bag`` copied to ``out`` without the messages on ``topic`` stamped in the open interval
    (``after``, ``before``) ns from ``START``: a tracker dropout or a stalled recorder."""
    with BagWriter(out) as writer:
        for t in bags.read_topics(bag):
            writer.add_topic(t)
        for message in bags.read_messages(bag):
            stamp = bags.stamp_ns(message.decode().header.stamp) - START
            if message.topic != topic or not after < stamp < before:
                writer.write(message.topic, message.timestamp, message.data)
    return out


@pytest.mark.parametrize("topic", ["/human/pose", "/joint_states"])
def test_a_gap_in_either_stream_is_refused_naming_the_bag_topic_place_length_and_bound(tmp_path, topic):
    # Messages every 10 ms; those at 410-890 ms gone: a 0.5 s gap that np.interp bridged with a
    # straight line, learnt as if demonstrated.
    demo = synthetic_demos(n_demos=1)[0]
    good = bags.write_demonstration_bag(tmp_path / "good", demo, START)
    gapped = without(good, tmp_path / "gapped", topic, 400_000_000, 900_000_000)
    message = (
        rf"bag {gapped}: {topic} has a gap of 0\.500 s between messages 40 and 41, 0\.400-0\.900 s after the "
        r"bag's first stamp, longer than the bound of 0\.150 s \(the floor of 0\.15 s; 10 x its median interval "
        r"0\.0100 s is less\)"
    )
    with pytest.raises(BagError, match=message):
        bags.read_demonstration(gapped)
    found = bags.read_demonstration_bags([good, gapped])  # refused among the others, which are read
    assert [d.name for d in found.demonstrations] == ["good"]
    assert list(found.bad) == [str(gapped)] and re.match(message, found.bad[str(gapped)])
    with pytest.raises(BagError, match=message):  # the strict reader refuses it, and lets the bound through
        bags.demonstrations_from_bags([good, gapped])
    assert len(bags.demonstrations_from_bags([good, gapped], max_stream_gap=0.6)[0]) == 2
    # The bound is a parameter (seconds, for both streams): allowed, the gap is bridged as before.
    recorded = bags.read_demonstration(gapped, max_stream_gap=0.6)
    assert len(recorded.stamps) == len(demo) - (49 if topic == "/human/pose" else 0)
    with pytest.raises(BagError, match=r"gap of 0\.500 s .* longer than the bound of 0\.400 s \(max_stream_gap\)"):
        bags.read_demonstration(gapped, max_stream_gap=0.4)


@pytest.mark.parametrize("topic", ["/human/pose", "/joint_states"])
def test_a_gap_of_up_to_ten_intervals_is_bridged_and_a_longer_one_refused(tmp_path, topic):
    # Both streams at 50 Hz: 10 intervals (0.2 s) are more than the floor, and the bound.
    demo = synthetic_demos(n_demos=1, period=0.02)[0]
    good = bags.write_demonstration_bag(tmp_path / "good", demo, START)
    nine = without(good, tmp_path / "nine", topic, 500_000_000, 700_000_000)  # 9 dropped: 200 ms
    recorded = bags.read_demonstration(nine)
    kept = np.r_[0:26, 35 : len(demo)] if topic == "/human/pose" else np.arange(len(demo))
    np.testing.assert_allclose(recorded.human, demo.human_positions[kept], atol=1e-9)
    ten = without(good, tmp_path / "ten", topic, 500_000_000, 720_000_000)  # 10 dropped: 220 ms
    with pytest.raises(
        BagError,
        match=rf"{topic} has a gap of 0\.220 s between messages 25 and 26, .* longer than the bound of 0\.210 s "
        r"\(10 x its median interval 0\.0200 s, in whole intervals\)",
    ):
        bags.read_demonstration(ten)
    several = without(ten, tmp_path / "several", topic, 1_000_000_000, 1_250_000_000)
    with pytest.raises(BagError, match=r"gap of 0\.220 s .*; 2 gaps over the bound, the longest 0\.260 s"):
        bags.read_demonstration(several)


@pytest.mark.parametrize("topic", ["/human/pose", "/joint_states"])
def test_a_fast_stream_may_bridge_the_floor_of_0_15_s_and_no_more(tmp_path, topic):
    # Both streams at 100 Hz, where 10 intervals are 0.1 s: the floor MIN_GAP_BOUND is the bound
    # (until cff247d's rule, 10 dropped messages, 0.11 s, were refused here).
    demo = synthetic_demos(n_demos=1)[0]
    good = bags.write_demonstration_bag(tmp_path / "good", demo, START)
    bags.read_demonstration(without(good, tmp_path / "ten", topic, 500_000_000, 610_000_000))  # 0.11 s
    bags.read_demonstration(without(good, tmp_path / "fourteen", topic, 500_000_000, 650_000_000))  # 0.15 s
    with pytest.raises(BagError, match=rf"{topic} has a gap of 0\.160 s .* longer than the bound of 0\.150 s"):
        bags.read_demonstration(without(good, tmp_path / "fifteen", topic, 500_000_000, 660_000_000))


def test_gaps_outside_the_span_both_streams_cover_are_not_used_and_not_refused(tmp_path):
    demo = synthetic_demos(n_demos=1)[0]
    # The robot (every 2 ms) recording from 300 ms before the first pose, paused for 200 ms before it.
    early = write_offset_bag(tmp_path / "early", demo, START, -300_000_000, 0)
    paused = without(early, tmp_path / "paused", "/joint_states", -250_000_000, -50_000_000)
    assert len(bags.read_demonstration(paused).stamps) == len(demo)
    # Paused across the first pose: that pose's joints would be bridged over 200 ms.
    across = without(early, tmp_path / "across", "/joint_states", -100_000_000, 100_000_000)
    with pytest.raises(BagError, match=r"/joint_states has a gap of 0\.200 s .* 0\.200-0\.400 s after the bag's"):
        bags.read_demonstration(across)
    # The robot starting 300 ms late and the tracker dropping out before it: those poses are left
    # out (the share the robot may miss allowing it), the gap with them; the rest is read.
    late = write_offset_bag(tmp_path / "late", demo, START, 300_000_000, 0)
    dropout = without(late, tmp_path / "dropout", "/human/pose", 50_000_000, 250_000_000)
    recorded = bags.read_demonstration(dropout, max_uncovered_share=0.3)
    assert recorded.trimmed == (11, 0) and recorded.stamps[0] == START + 300_000_000


def test_a_bound_that_is_not_a_positive_number_of_seconds_is_refused_once(demo_bags):
    folder, _ = demo_bags
    for bound in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(BagError, match="max_stream_gap must be positive and finite"):
            bags.read_demonstration_bags([folder], max_stream_gap=bound)


def write_streams(path: Path, pose_times, robot_times, joints, velocities=None) -> Path:
    """A bag with poses (x = sin t) at ``pose_times`` and joint states ``joints`` ``(len(robot_times), 2)``
    (and ``velocities``, if given) at ``robot_times``, both in seconds from ``START``: any stamps a
    driver or tracker might give."""
    return write_publishers(path, pose_times, [(("j1", "j2"), robot_times, joints, velocities)])


POSES = np.arange(0, 4.0, 0.01)  # a 100 Hz tracker for 4 s
ROBOT = np.arange(0, 4.0, 0.002)  # a 500 Hz joint_states


def moving(t) -> np.ndarray:
    return np.column_stack([np.sin(t), np.cos(t)])


def test_a_joint_state_pause_while_the_robot_stands_still_is_bridged_exactly(tmp_path):
    # The robot moves 0-2 s, stands still 2-2.5 s and moves on; its driver publishes on change only,
    # so joint_states pause 0.5 s (a reviewer's reproduction: refused until now).
    joint = np.minimum(ROBOT, 2.0) + np.maximum(ROBOT - 2.5, 0.0)
    q = np.column_stack([joint, 0.1 * joint])
    pause = (ROBOT > 2.0) & (ROBOT < 2.5)
    assert np.ptp(q[(ROBOT >= 2.0) & (ROBOT <= 2.5)], axis=0).max() == 0
    recorded = bags.read_demonstration(write_streams(tmp_path / "still", POSES, ROBOT[~pause], q[~pause]))
    want = np.column_stack([np.interp(POSES, ROBOT, c) for c in q.T])
    np.testing.assert_allclose(recorded.robot, want, atol=1e-12)  # bridged exactly
    # A driver at a fixed rate repeats equal messages while the robot stands still: there equal ends
    # do not show that it stood still. Out 1 rad and back home during 1.5 s lost (a second reviewer's
    # reproduction: read, the excursion gone) is refused.
    out = (ROBOT > 1.0) & (ROBOT < 2.5)
    home = np.column_stack([np.where(out, np.sin(np.pi * (ROBOT - 1.0) / 1.5), 0.0), np.zeros_like(ROBOT)])
    with pytest.raises(BagError, match=r"/joint_states has a gap of 1\.50\d s"):
        bags.read_demonstration(write_streams(tmp_path / "out_and_back", POSES, ROBOT[~out], home[~out]))
    # The same 0.5 s stall while the robot moves is a real dropout, still refused.
    moved = moving(ROBOT)
    with pytest.raises(BagError, match=r"/joint_states has a gap of 0\.500 s between messages 1000 and 1001"):
        bags.read_demonstration(write_streams(tmp_path / "stall", POSES, ROBOT[~pause], moved[~pause]))


def test_bursty_or_slowing_tracker_stamps_are_read_and_a_dropout_in_them_refused(tmp_path):
    # A 240 Hz tracker stamped on receipt in bursts of 4 (median interval 0.1 ms: the bound was 1 ms,
    # 239 gaps refused), and a 100 Hz one slowing to 9 Hz for 1.5 s, nothing lost (refused: 0.111 s).
    bursts = np.concatenate([t + np.arange(4) * 1e-4 for t in np.arange(0, 4.0, 4 / 240)])
    slowing = np.concatenate([np.arange(0, 1.5, 0.01), np.arange(1.5, 3.0, 1 / 9), np.arange(3.0, 4.0, 0.01)])
    for name, poses in (("bursts", bursts), ("slowing", slowing)):
        recorded = bags.read_demonstration(write_streams(tmp_path / name, poses, ROBOT, moving(ROBOT)))
        assert len(recorded.stamps) == len(poses)
    # A 2 s dropout in the bursty stream: the floor, not the 1 ms median, is the bound.
    lost = bursts[(bursts < 1.0) | (bursts > 3.0)]
    with pytest.raises(
        BagError, match=r"/human/pose has a gap of 2\.0\d\d s .* bound of 0\.150 s \(the floor of 0\.15 s"
    ):
        bags.read_demonstration(write_streams(tmp_path / "dropout", lost, ROBOT, moving(ROBOT)))


def test_a_stream_of_too_few_messages_for_a_rate_is_bound_by_the_floor(tmp_path):
    # joint_states of 3 messages (0, 10 ms, 4 s) or 2 (0, 3.99 s): 10 x their median can never be
    # exceeded, so a 3.99 s straight line was read.
    for name, times in (("three", np.array([0.0, 0.01, 4.0])), ("two", np.array([0.0, 3.99]))):
        with pytest.raises(
            BagError,
            match=r"/joint_states has a gap of 3\.990 s .* longer than the bound of 0\.150 s \(the floor of 0\.15 s: "
            r"[12] interval\(s\) are too few for a median\)",
        ):
            bags.read_demonstration(write_streams(tmp_path / name, POSES, times, moving(times)))
    # A robot standing still throughout, its driver publishing on change: 2 messages are exact.
    still = bags.read_demonstration(write_streams(tmp_path / "still", POSES, np.array([0.0, 3.99]), [[1, 2], [1, 2]]))
    np.testing.assert_array_equal(still.robot, np.tile([1.0, 2.0], (len(POSES), 1)))


@pytest.mark.parametrize(("rate", "jitter"), [(100, 300_000), (30, 1_000_000)])
def test_stamp_jitter_does_not_turn_nine_lost_messages_into_a_refusal(rate, jitter):
    # Until now a gap of exactly 10 intervals was the bound: 0.3 ms of jitter refused 9 lost messages
    # of a 100 Hz tracker in half the bags. At 30 Hz the bound is 10 intervals (more than the floor),
    # counted in whole ones; 10 lost (11 intervals) are refused whatever the jitter.
    rng = np.random.default_rng(0)
    period = 10**9 // rate

    def refused(lost: int) -> int:
        count = 0
        for _ in range(200):
            t = np.arange(400) * period + rng.normal(0, jitter, 400).round().astype(np.int64)
            t = np.delete(t, np.arange(200, 200 + lost))
            try:
                bags._check_gaps(Path("b"), "/human/pose", t, (int(t[0]), int(t[-1])), int(t[0]), None)
            except BagError:
                count += 1
        return count

    assert refused(9) == 0
    assert refused(10) == (200 if rate == 30 else 0)  # at 100 Hz, 0.11 s is within the floor
    assert refused(15) == 200


def test_a_stale_first_joint_state_grazing_the_first_pose_costs_what_it_does_to_that_pose(tmp_path):
    # joint_states from 1 ms after the first pose, plus one 2 s before it (the driver's state at
    # start-up): the first pose is bridged across 2.001 s but 1 ms from a real message (it errs as at
    # the middle of a 0.089 s gap). Refused until now; without that early message the bag was read.
    robot = ROBOT + 0.001
    stale = np.r_[-2.0, robot]
    recorded = bags.read_demonstration(
        write_streams(tmp_path / "stale", POSES, stale, np.vstack([[0, 0], moving(robot)]))
    )
    fresh = bags.read_demonstration(write_streams(tmp_path / "fresh", POSES, robot, moving(robot)))
    assert len(recorded.stamps) == len(fresh.stamps) == len(POSES)
    np.testing.assert_allclose(recorded.robot, fresh.robot, atol=1e-3)
    np.testing.assert_allclose(recorded.robot[1:], fresh.robot[1:], atol=1e-12)
    # The real joint states starting 100 ms after the first pose: the first 10 are bridged from 2 s back.
    late = np.r_[-2.0, ROBOT[ROBOT >= 0.1]]
    with pytest.raises(
        BagError,
        match=r"/joint_states has a gap of 2\.100 s between messages 0 and 1, 0\.000-2\.100 s after the bag's first "
        r"stamp \(it reaches past the first or last pose kept: the poses in it are bridged as at the middle of a "
        r"0\.894 s gap\), longer than "
        r"the bound of 0\.150 s",
    ):
        bags.read_demonstration(write_streams(tmp_path / "late", POSES, late, np.vstack([[0, 0], moving(late[1:])])))


def test_a_non_finite_joint_velocity_falls_back_to_the_positions_differences(tmp_path):
    """A driver that does not measure a velocity sends NaN: the live nodes take it as none, the bag
    reader refused the whole bag ("message 700 on /joint_states has NaN or infinite velocities")."""
    velocities = np.column_stack([np.cos(ROBOT), -np.sin(ROBOT)])
    good = bags.read_demonstration(write_streams(tmp_path / "good", POSES, ROBOT, moving(ROBOT), velocities))
    np.testing.assert_allclose(good.robot_velocities[:, 0], np.cos((good.stamps - START) / 1e9), atol=1e-6)
    without_velocities = bags.read_demonstration(write_streams(tmp_path / "none", POSES, ROBOT, moving(ROBOT)))
    assert without_velocities.robot_velocities is None
    nan_once, inf_once, nan_throughout = velocities.copy(), velocities.copy(), np.full_like(velocities, np.nan)
    nan_once[700, 1], inf_once[3, 0] = np.nan, np.inf
    for name, sent in (("nan_once", nan_once), ("inf_once", inf_once), ("nan_throughout", nan_throughout)):
        bag = write_streams(tmp_path / name, POSES, ROBOT, moving(ROBOT), sent)
        recorded = bags.read_demonstration(bag)
        assert recorded.robot_velocities is None, name  # every joint's, not only the one with the NaN
        np.testing.assert_array_equal(recorded.robot, without_velocities.robot)
        (demo,), _ = bags.demonstrations_from_bags([bag])
        np.testing.assert_array_equal(demo.robot, bags.resample(without_velocities, demo.period).robot)
        assert np.all(np.isfinite(demo.robot))
    # A NaN or infinite position is still refused, naming the message.
    for name, value in (("nan_position", np.nan), ("inf_position", -np.inf)):
        positions = moving(ROBOT)
        positions[700, 1] = value
        with pytest.raises(BagError, match=rf"bag .*{name}: message 700 on /joint_states has NaN or infinite values"):
            bags.read_demonstration(write_streams(tmp_path / name, POSES, ROBOT, positions, velocities))


@pytest.mark.parametrize(("row", "axis", "value"), [(123, 0, np.nan), (0, 1, np.inf), (399, 0, -np.inf)])
def test_a_non_finite_human_pose_is_refused_naming_the_bag_message_and_topic(tmp_path, row, axis, value):
    """Like a NaN joint state (above), a NaN pose must not reach the database as a position."""
    poses = np.column_stack([np.sin(POSES), np.zeros_like(POSES)])
    good = bags.read_demonstration(
        write_publishers(tmp_path / "good", POSES, [(("j1", "j2"), ROBOT, moving(ROBOT), None)], poses)
    )
    np.testing.assert_array_equal(good.human, poses)  # every pose read, as written
    poses[row, axis] = value
    bag = write_publishers(tmp_path / "human_nan", POSES, [(("j1", "j2"), ROBOT, moving(ROBOT), None)], poses)
    with pytest.raises(BagError, match=rf"^bag \S*human_nan: message {row} on /human/pose has NaN or infinite values$"):
        bags.read_demonstration(bag)


def write_publishers(path: Path, pose_times, publishers, pose_xy=None) -> Path:
    """A bag with poses (x = sin t, or ``pose_xy`` ``(len(pose_times), 2)`` if given) at ``pose_times``
    and, on ``/joint_states``, the messages of every publisher ``(names, times, positions (len(times),
    len(names)), velocities or None)`` (times in seconds from ``START``), merged in stamp order, as an
    arm's and a gripper's driver publish."""
    store = bags.typestore().types
    Time, Header = store["builtin_interfaces/msg/Time"], store["std_msgs/msg/Header"]  # noqa: N806
    Point, Quaternion, Pose = (store[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Pose"))  # noqa: N806
    PoseStamped, JointState = store[bags.POSE], store[bags.JOINT_STATE]  # noqa: N806

    def header(ns: int, frame: str) -> object:
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    events = [(START + round(t * 1e9), -1, i) for i, t in enumerate(pose_times)]
    events += [
        (START + round(t * 1e9), p, i) for p, (_, times, _, _) in enumerate(publishers) for i, t in enumerate(times)
    ]
    with BagWriter(path) as writer:
        writer.add_topic(Topic("/human/pose", bags.POSE, (make_qos(),)))
        writer.add_topic(Topic("/joint_states", bags.JOINT_STATE, (make_qos(),)))
        for stamp, publisher, i in sorted(events):
            if publisher >= 0:
                names, _, positions, velocities = publishers[publisher]
                velocity = np.zeros(0) if velocities is None else np.asarray(velocities[i], dtype=float)
                state = JointState(
                    header(stamp, ""), list(names), np.asarray(positions[i], float), velocity, np.zeros(0)
                )
                writer.write_message("/joint_states", stamp, state)
            else:
                x, y = (np.sin(pose_times[i]), 0.0) if pose_xy is None else pose_xy[i]
                position = Point(x=float(x), y=float(y), z=0.0)
                writer.write_message(
                    "/human/pose", stamp, PoseStamped(header(stamp, "world"), Pose(position, Quaternion(0, 0, 0, 1)))
                )
    return path


ARM = np.arange(0, 4.0, 0.002)  # the arm's driver at 500 Hz
GRIPPER = np.arange(0.0005, 4.0, 0.02)  # the gripper's at 50 Hz, on its own clock ticks


def arm(times, velocities: bool = True) -> tuple:
    return ("j1", "j2"), times, moving(times), np.column_stack([np.cos(times), -np.sin(times)]) if velocities else None


def gripper(times, velocities: bool = True) -> tuple:
    return ("finger",), times, 0.04 * np.sin(times)[:, None], 0.04 * np.cos(times)[:, None] if velocities else None


def test_an_arm_and_a_gripper_publishing_joint_states_apart_are_read_joint_by_joint(tmp_path):
    """Every message had to carry every joint: a robot whose arm and gripper publish on /joint_states
    apart was refused (``joint(s) ['finger'] missing``), as the live nodes already read it."""
    bag = write_publishers(tmp_path / "split", POSES, [arm(ARM), gripper(GRIPPER)])
    recorded = bags.read_demonstration(bag)
    assert recorded.joint_names == recorded.all_joint_names == ("j1", "j2", "finger")  # the order first named
    t = (recorded.stamps - START) / 1e9
    want = np.column_stack([np.interp(t, ARM, np.sin(ARM)), np.interp(t, ARM, np.cos(ARM))])
    np.testing.assert_allclose(recorded.robot[:, :2], want, atol=1e-12)  # each joint from its own messages' stamps
    # The gripper's held for the poses before its first message and after its last (within one of its intervals).
    np.testing.assert_allclose(recorded.robot[:, 2], np.interp(t, GRIPPER, 0.04 * np.sin(GRIPPER)), atol=1e-12)
    np.testing.assert_allclose(
        recorded.robot_velocities[:, 2], np.interp(t, GRIPPER, 0.04 * np.cos(GRIPPER)), atol=1e-12
    )
    # Named in another order (or some of them only): each by name.
    reordered = bags.read_demonstration(bag, joint_names=["finger", "j2"])
    np.testing.assert_array_equal(reordered.robot, recorded.robot[:, [2, 1]])
    # The same stamp from both drivers at once (one clock tick): each joint's stamps still rise.
    both = write_publishers(tmp_path / "same_tick", POSES, [arm(ARM), gripper(ARM[::10])])
    ticks = ARM[::10]
    np.testing.assert_allclose(
        bags.read_demonstration(both).robot[:, 2], np.interp(t, ticks, 0.04 * np.sin(ticks)), atol=1e-12
    )
    # Velocities from one driver only: none are kept, every joint's come from its positions.
    assert (
        bags.read_demonstration(
            write_publishers(tmp_path / "part", POSES, [arm(ARM), gripper(GRIPPER, False)])
        ).robot_velocities
        is None
    )
    (demo,), _ = bags.demonstrations_from_bags([bag])
    assert demo.joint_names == ("j1", "j2", "finger") and np.all(np.isfinite(demo.robot))


def test_bags_whose_messages_carry_every_joint_read_as_before(tmp_path):
    """One series of all joints: the joints interpolated at the poses exactly as the reader did."""
    velocities = np.column_stack([np.cos(ROBOT), -np.sin(ROBOT)])
    recorded = bags.read_demonstration(write_streams(tmp_path / "one", POSES, ROBOT, moving(ROBOT), velocities))
    stamps = START + np.round(ROBOT * 1e9).astype(np.int64)
    t, tr = (recorded.stamps - recorded.stamps[0]).astype(float), (stamps - recorded.stamps[0]).astype(float)
    np.testing.assert_array_equal(recorded.robot, np.stack([np.interp(t, tr, c) for c in moving(ROBOT).T], axis=1))
    np.testing.assert_array_equal(
        recorded.robot_velocities, np.stack([np.interp(t, tr, c) for c in velocities.T], axis=1)
    )


def test_each_joint_s_own_messages_are_checked_and_the_joint_named(tmp_path):
    """Stamps, gaps, coverage and values are checked on the messages that carry each joint."""

    def read(name: str, *publishers) -> None:
        bags.read_demonstration(write_publishers(tmp_path / name, POSES, list(publishers)))

    with pytest.raises(
        BagError,
        match=r"bag .*nothing: joint\(s\) \['wrist'\] missing from every message on /joint_states "
        r"\(has \['j1', 'j2', 'finger'\]\)",
    ):
        bags.read_demonstration(
            write_publishers(tmp_path / "nothing", POSES, [arm(ARM), gripper(GRIPPER)]), joint_names=["j1", "wrist"]
        )
    # The gripper (its message k the 11 k + 1st on the topic) stalls for 0.5 s while the arm goes on.
    stalled = GRIPPER[(GRIPPER < 1.0) | (GRIPPER > 1.5)]
    with pytest.raises(
        BagError,
        match=r"/joint_states \(joint\(s\) \['finger'\]\) has a gap of 0\.520 s between messages 540 and 801, "
        r"0\.9\d\d-1\.5\d\d s after the bag's first stamp, longer than the bound of 0\.210 s",
    ):
        read("gripper_stall", arm(ARM), gripper(stalled))
    # The gripper's driver started late: its joint does not cover the poses, though the arm does.
    with pytest.raises(BagError, match=r"the robot on /joint_states \(1700000001\.00\d-.* does not cover 2\d\.\d% of"):
        read("gripper_late", arm(ARM), gripper(GRIPPER[GRIPPER >= 1.0]))
    # A gripper stamp repeated: its message named by its number on the topic.
    repeated = GRIPPER.copy()
    repeated[50] = repeated[49]
    with pytest.raises(
        BagError,
        match=r"header stamps on /joint_states \(joint\(s\) \['finger'\]\) are out of order or repeated: "
        r"message 541 .* repeats the stamp of message 540",
    ):
        read("gripper_repeated", arm(ARM), gripper(repeated))
    names, times, positions, velocities = gripper(GRIPPER)
    positions = positions.copy()
    positions[50, 0] = np.nan
    with pytest.raises(BagError, match=r"message 551 on /joint_states has NaN or infinite values"):
        read("gripper_nan", arm(ARM), (names, times, positions, velocities))
    with pytest.raises(
        BagError, match=r"joint\(s\) \['finger'\] in 1 message\(s\) on /joint_states, a demonstration needs 2"
    ):
        read("gripper_once", arm(ARM), gripper(GRIPPER[:1]))


def test_a_hidden_folder_beside_task_folders_is_no_task(demo_bags, tmp_path):
    """Every sub-folder of a folder of tasks counts as a task, and one without bags is reported: a
    hidden one (a checkout's .git, an editor's) is neither."""
    _, demos = demo_bags
    for k, task in enumerate(("reach", "wave")):
        bags.write_demonstration_bag(tmp_path / "tasks" / task / "demo_0", demos[k], START)
    (tmp_path / "tasks" / ".git" / "objects").mkdir(parents=True)
    found, bad = bags.find_bag_folders([tmp_path / "tasks"])
    assert [b.parent.name for b in found] == ["reach", "wave"] and bad == {}


def test_a_stop_as_the_stage_is_made_leaves_no_stage_behind(tmp_path, monkeypatch):
    """A stop landing once the stage was made but before the block that removes it began left it
    behind (``.bags.<random>.tmp``), and so the folder made to hold it: the stop now raises once the
    stage is in that block's hands. The making itself delivers it, as ``hdb_make_bags`` runs
    (``raising``: the stop raises where the main thread is)."""
    make = Path.mkdir

    def make_then_stop(path, *args, **kwargs):
        make(path, *args, **kwargs)
        if path.name.endswith(".tmp"):
            os.kill(os.getpid(), signal.SIGTERM)  # its handler runs before kill returns

    monkeypatch.setattr(Path, "mkdir", make_then_stop)
    with stop_on_signals() as requested, pytest.raises(Interrupted) as raised:
        with requested.raising(Interrupted), bags.staging_folder(tmp_path / "out" / "bags"):
            pytest.fail("the block ran after the stop")
    assert raised.value.signum == signal.SIGTERM and list(tmp_path.iterdir()) == []
