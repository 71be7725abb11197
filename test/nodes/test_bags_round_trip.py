"""hdb_record of an hdb_replay gives back the bag's messages and stamps (restamped: the playback time at
any rate); committed bags open with rosbags and mcap."""

import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hdb_collab.bags import BagWriter, Topic, bag_folders, read_messages, read_topics, typestore
from hdb_collab.live.conversions import NS, stamp_ns
from hdb_collab.live.processes import node_command
from hdb_collab.nodes.make_bags import main as make_bags_main
from hdb_collab.nodes.probe import GraphProbe
from hdb_collab.nodes.record import parse_options as record_options
from hdb_collab.nodes.replay import DEFAULT_CLOCK_RATE, parse_options
from test.nodes.conftest import BAGS, wait_for_log


def test_a_recorded_replay_holds_the_same_messages_and_stamps(group, tmp_path):
    bag = BAGS / "Trapezoid_Worm" / "demo_3"
    topics = ["/human/pose", "/joint_states"]
    group.start("hdb_record", node_command("record", str(tmp_path / "copy"), "--topics", *topics))
    # The recorder subscribes once it sees the replay's publishers; the replay waits for it.
    group.run("hdb_replay", node_command("replay", str(bag), "--subscribers", "1", "--wait", "60"), timeout=120)
    group.stop("hdb_record")
    original, copy = read_messages(bag), read_messages(tmp_path / "copy")
    for topic in topics:
        sent = [m for m in original if m.topic == topic]
        got = [m for m in copy if m.topic == topic]
        assert len(got) == len(sent), topic
        assert [m.data for m in got] == [m.data for m in sent], topic  # byte for byte, header stamps included
        # Played at the recorded timing: receive times keep the recorded spacing.
        recorded = np.diff([m.timestamp for m in sent]) / 1e9
        received = np.diff([m.timestamp for m in got]) / 1e9
        assert abs(received.sum() - recorded.sum()) < 0.1 * recorded.sum() + 0.5
    recorded_topics = {t.name: t for t in read_topics(tmp_path / "copy")}
    assert recorded_topics["/human/pose"].msgtype == "geometry_msgs/msg/PoseStamped"
    assert recorded_topics["/human/pose"].offered_qos[0].reliability.name == "RELIABLE"
    assert "version: 9" in (tmp_path / "copy" / "metadata.yaml").read_text()


def test_a_restamped_replay_at_another_rate_is_stamped_when_it_is_published(group, tmp_path):
    bag = BAGS / "Trapezoid_Worm" / "demo_3"  # 4 s of poses, played in 2 s
    group.start("hdb_record", node_command("record", str(tmp_path / "copy"), "--topics", "/human/pose"))
    replay = node_command("replay", str(bag), "--topics", "/human/pose", "--rate", "2", "--restamp", "--wait", "60")
    group.run("hdb_replay", replay, timeout=120)
    group.stop("hdb_record")
    got = read_messages(tmp_path / "copy")
    assert len(got) == len(read_messages(bag, ["/human/pose"]))
    # The recorder stamps each message with its receive time, on the same clock: a stamp is its
    # publish time, a little before it arrives (one offset for the bag ran 2 s ahead by the end).
    lag = np.array([m.timestamp - stamp_ns(m.decode().header.stamp) for m in got]) / NS
    assert lag.min() >= 0.0 and lag.max() < 0.5 and np.median(lag) < 0.05, (lag.min(), np.median(lag), lag.max())


@pytest.mark.parametrize("duration", ["0", "-1", "nan"])
def test_a_recording_of_no_positive_duration_is_refused_before_a_bag_is_made(duration, group, tmp_path, capsys):
    """``--duration 0`` stopped the node inside its start, the bag open: it exited 0 and left an MCAP
    file with no metadata.yaml."""
    with pytest.raises(SystemExit):
        record_options(["hdb_record", "out", "--topics", "/x", "--duration", duration])
    assert "--duration must be a positive number of seconds" in capsys.readouterr().err
    out = tmp_path / "run"
    command = node_command("record", str(out), "--topics", "/human/pose", "--duration", duration)
    group.start("hdb_record", command)
    assert group.children["hdb_record"].wait(30) != 0, group.log("hdb_record")
    assert "--duration must be a positive number of seconds" in group.log("hdb_record")
    assert not out.exists()


def test_a_recording_of_an_invalid_topic_name_is_refused_in_one_line_before_a_bag_is_made(group, tmp_path, capsys):
    """rclpy's own check raised a traceback from inside the node."""
    with pytest.raises(SystemExit):
        record_options(["hdb_record", "out", "--topics", "/human/pose", "bad name"])
    assert "--topics 'bad name': Invalid topic name: topic name must not contain" in capsys.readouterr().err
    out = tmp_path / "run"
    group.start("hdb_record", node_command("record", str(out), "--topics", "bad name"))
    assert group.children["hdb_record"].wait(30) == 2, group.log("hdb_record")
    assert "Traceback" not in group.log("hdb_record") and not out.exists()


def test_a_short_recording_closes_its_bag(group, tmp_path):
    """A deadline passed while the node was being made stopped it there, the bag never closed."""
    out = tmp_path / "run"
    assert group.run("hdb_record", node_command("record", str(out), "--topics", "/x", "--duration", "1e-9"), 30) == 0
    assert "version: 9" in (out / "metadata.yaml").read_text()
    assert read_messages(out) == []


# hdb_record whose 100th message gets a SIGINT the moment the MCAP file has taken it, before the bag
# writer has counted it.
STOPPED_WHILE_WRITING = """
import os, signal, sys
from rosbags.rosbag2 import storage_mcap
from hdb_collab.nodes import record

stored, taken = storage_mcap.McapWriter.write, []

def write(self, *message):
    stored(self, *message)
    taken.append(1)
    if len(taken) == 100:
        os.kill(os.getpid(), signal.SIGINT)

storage_mcap.McapWriter.write = write
sys.exit(record.main(sys.argv))
"""


def test_a_recorder_stopped_while_it_writes_a_message_closes_a_whole_bag(group, tmp_path):
    """rclpy's Ctrl-C handler raised KeyboardInterrupt wherever the recorder was: of 60 stops while
    ~3000 messages a second arrived, one left a bag that did not read ("Truncated record") and two
    a bag holding one message more than its closing line (and metadata) said."""
    out = tmp_path / "copy"
    group.start("hdb_record", [sys.executable, "-c", STOPPED_WHILE_WRITING, str(out), "--topics", "/human/pose"])
    replay = node_command("replay", str(BAGS / "Trapezoid_Worm" / "demo_3"), "--topics", "/human/pose", "--wait", "60")
    group.start("hdb_replay", replay)
    group.wait("hdb_record", 60)
    wrote = int(re.search(r"wrote (\d+) messages", group.log("hdb_record")).group(1))
    metadata = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(read_messages(out)) == wrote == metadata["message_count"] >= 100


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("playing", [False, True], ids=["waiting", "playing"])
def test_a_replay_stopped_by_a_signal_exits_cleanly(sig, playing, group, domain):
    """Waiting for subscribers or playing: rclpy's SIGTERM handler shut the context down under the
    replay's next publish or subscriber count, and it exited 1 with a traceback (20 of 20 stops)."""
    bag = str(BAGS / "GShape_JShape" / "demo_1")
    if playing:
        child = group.start("hdb_replay", node_command("replay", bag, "--loop", "--rate", "4", "--subscribers", "0"))
        wait_for_log(group, "hdb_replay", "played")  # a pass is over, the next is playing
    else:
        child = group.start("hdb_replay", node_command("replay", bag, "--wait", "60"))
        with GraphProbe(domain) as probe:
            probe.wait_for_publishers("/joint_states", 1)  # made: it waits for subscribers now
    child.send_signal(sig)
    assert child.wait(10) == 0, group.log("hdb_replay")
    assert "Traceback" not in group.log("hdb_replay"), group.log("hdb_replay")


@pytest.mark.parametrize("bag", bag_folders([BAGS / "GShape_JShape", BAGS / "Trapezoid_Worm"]), ids=lambda b: b.name)
def test_committed_bags_open_with_rosbags_and_mcap(bag):
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert sum(1 for _ in reader.messages()) == reader.message_count
    assert set(counts) == {"/human/pose", "/joint_states"}
    assert counts["/human/pose"] == counts["/joint_states"] > 500
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as handle:
        reader = make_reader(handle)
        schemas = {s.name: s.encoding for s in reader.get_summary().schemas.values()}
        seen = sum(1 for _ in reader.iter_messages())
    assert schemas == {"geometry_msgs/msg/PoseStamped": "ros2msg", "sensor_msgs/msg/JointState": "ros2msg"}
    assert seen == sum(counts.values())


@pytest.mark.parametrize(
    ("arguments", "clock"),
    [
        (["--clock", "b"], DEFAULT_CLOCK_RATE),  # the bag after a bare --clock: argparse took it for the rate
        (["b", "--clock"], DEFAULT_CLOCK_RATE),
        (["--clock", "100", "b"], 100.0),
        (["--clock=5", "b"], 5.0),
        (["b"], None),
    ],
)
def test_hdb_replay_reads_clock_with_or_without_a_rate_before_or_after_the_bag(arguments, clock):
    options = parse_options(["hdb_replay", *arguments, "--ros-args", "-r", "__ns:=/x"])
    assert (options.bag, options.clock) == (Path("b"), clock)


def test_hdb_replay_refuses_a_clock_rate_that_is_no_positive_number(capsys):
    for rate in ("0", "-3", "inf"):
        with pytest.raises(SystemExit):
            parse_options(["hdb_replay", "b", "--clock", rate])
        assert "--clock must be a positive rate in Hz" in capsys.readouterr().err


@pytest.mark.parametrize(
    "parse",
    [parse_options, record_options, make_bags_main],
    ids=["hdb_replay", "hdb_record", "hdb_make_bags"],
)
@pytest.mark.parametrize("ros_arguments", [["--ros-args", "--bogus"], ["--ros-args", "-p", "x:=1", "--wait", "1"]])
def test_the_tools_refuse_ros_arguments_rclpy_cannot_read_as_a_usage_error(parse, ros_arguments, capsys):
    """rclpy's UnknownROSArgsError was a traceback (a tool option after --ros-args without a closing --)."""
    with pytest.raises(SystemExit) as stopped:
        parse(["tool", "b", "--topics", "/a", *ros_arguments])
    assert stopped.value.code == 2
    assert "unknown ROS arguments" in capsys.readouterr().err


def empty_bags(tmp_path: Path) -> dict[str, Path]:
    """A bag with no topic (``hdb_record`` of topics that never appeared) and one with a topic but no message."""
    none = BagWriter(tmp_path / "no_topic")
    none.close()
    silent = BagWriter(tmp_path / "no_message")
    silent.add_topic(Topic("/human/pose", "geometry_msgs/msg/PoseStamped"))
    silent.close()
    mixed = BagWriter(tmp_path / "mixed")  # a message on /note only
    mixed.add_topic(Topic("/human/pose", "geometry_msgs/msg/PoseStamped"))
    mixed.add_topic(Topic("/note", "std_msgs/msg/String"))
    mixed.write_message("/note", 1_700_000_000_000_000_000, typestore().types["std_msgs/msg/String"](data="x"))
    mixed.close()
    return {"no topic": tmp_path / "no_topic", "no message": tmp_path / "no_message", "mixed": tmp_path / "mixed"}


@pytest.mark.parametrize("loop", [False, True], ids=["once", "loop"])
def test_a_bag_with_nothing_to_play_is_refused_up_front(loop, group, tmp_path):
    """With --loop such a bag spun at full CPU, ``played 0 messages`` 7715 times in 3 s; without it
    the replay exited 0 having played nothing."""
    bags = empty_bags(tmp_path)
    cases = {
        "no topic": [str(bags["no topic"])],
        "no message": [str(bags["no message"])],
        "none on the topics asked for": [str(bags["mixed"]), "--topics", "/human/pose"],
    }
    for k, (name, arguments) in enumerate(cases.items()):
        extra = ["--loop"] if loop else []
        child = group.start(f"r{k}", node_command("replay", *arguments, *extra, "--subscribers", "0"))
        try:
            code = child.wait(30)
        except subprocess.TimeoutExpired:
            code = None
        log = group.log(f"r{k}")
        assert code == 1, f"{name}: exit {code}\n{log}"
        assert re.search(r"bag .* has no message(s)? (on \[.*\] )?to play", log), f"{name}:\n{log}"
        assert "played" not in log and "Traceback" not in log, f"{name}:\n{log}"


def test_a_bag_that_cannot_be_read_is_refused_in_one_line_naming_the_file_and_why(group, tmp_path):
    """An empty MCAP file was "cannot open bag ...: File '...' seems to be empty.", metadata that is no
    YAML rosbags' parser error over eight lines, a missing MCAP file "Some database files are missing"."""
    renamed = "metadata.yaml lists demo_3.mcap, which does not exist (the folder has x.mcap)"
    cases = {
        "empty": (lambda bag: (bag / "demo_3.mcap").write_bytes(b""), "demo_3.mcap is empty"),
        "not_yaml": (lambda bag: (bag / "metadata.yaml").write_text("a: [b\n: {\n"), "metadata.yaml is not YAML ("),
        "renamed": (lambda bag: (bag / "demo_3.mcap").rename(bag / "x.mcap"), renamed),
    }
    for name, (spoil, reason) in cases.items():
        bag = shutil.copytree(BAGS / "Trapezoid_Worm" / "demo_3", tmp_path / name)
        spoil(bag)
        child = group.start(name, node_command("replay", str(bag), "--subscribers", "0"))
        assert child.wait(30) == 1, group.log(name)
        lines = group.log(name).splitlines()
        assert len(lines) == 1, lines
        said = re.escape(f"bag {bag}: {reason}")
        assert re.fullmatch(rf"\[FATAL\] \[[\d.]+\] \[hdb_replay\]: {said}.*", lines[0]), lines


def test_a_bag_of_one_instant_is_played_once_but_refused_for_a_loop(group, tmp_path):
    """Its passes took no time: a loop of them spun at full CPU."""
    mixed = empty_bags(tmp_path)["mixed"]  # one message on /note
    once = group.start("once", node_command("replay", str(mixed), "--topics", "/note", "--subscribers", "0"))
    assert once.wait(30) == 0, group.log("once")
    looped = node_command("replay", str(mixed), "--topics", "/note", "--loop", "--subscribers", "0")
    child = group.start("loop", looped)
    assert child.wait(30) == 1, group.log("loop")
    assert "spans no time (its messages share one stamp): it cannot be looped" in group.log("loop")


@pytest.mark.parametrize(
    ("arguments", "reason"),
    [
        (["--rate", "inf"], "--rate must be a positive, finite speed factor, got inf"),
        (["--rate", "0"], "--rate must be a positive, finite speed factor, got 0"),
        (["--subscribers", "-1"], "--subscribers must be 0 or more, got -1"),
    ],
)
def test_hdb_replay_refuses_a_rate_or_subscriber_count_it_cannot_use(arguments, reason, capsys):
    with pytest.raises(SystemExit) as stopped:
        parse_options(["hdb_replay", "b", *arguments])
    assert stopped.value.code == 2 and reason in capsys.readouterr().err


@pytest.mark.parametrize("wait", ["nan", "inf", "-inf", "-1"])
def test_hdb_replay_refuses_a_wait_that_is_no_finite_number_of_seconds(wait, capsys):
    """``--wait nan`` (and ``inf``) waited for subscribers silently for good."""
    with pytest.raises(SystemExit) as stopped:
        parse_options(["hdb_replay", "b", f"--wait={wait}"])  # = : argparse takes -1 for an option
    assert stopped.value.code == 2
    assert f"--wait must be a finite number of seconds >= 0, got {wait}" in capsys.readouterr().err
    assert parse_options(["hdb_replay", "b", "--wait", "0"]).wait == 0.0


def test_hdb_replay_says_once_what_it_waits_for(group, domain):
    """The wait for subscribers (10 s by default) printed nothing until it gave up. It says so once,
    however often it looks again, and each change of a topic's subscribers once."""
    bag = str(BAGS / "GShape_JShape" / "demo_1")
    group.start("hdb_replay", node_command("replay", bag, "--wait", "60", "--subscribers", "2"))
    waiting = re.escape("waiting up to 60 s for 2 subscriber(s) on each of /human/pose, /joint_states")
    one_short = re.escape("/joint_states: 1 of 2 subscriber(s)")
    wait_for_log(group, "hdb_replay", waiting)
    with GraphProbe(domain) as probe:
        probe.wait_for_publishers("/joint_states", 1)
        subscription = probe.node.create_subscription(JointState, "/joint_states", lambda msg: None, 10)
        wait_for_log(group, "hdb_replay", one_short)  # the replay has seen the subscriber; still one short
        probe.node.destroy_subscription(subscription)
        wait_for_log(group, "hdb_replay", re.escape("/joint_states: 0 of 2 subscriber(s)"))
    group.stop("hdb_replay")
    log = group.log_path("hdb_replay").read_text()
    assert len(re.findall(waiting, log)) == 1, log
    assert len(re.findall(one_short, log)) == 1, log  # once a change, not once a look


def test_a_recording_names_the_topics_it_never_heard(group, domain, tmp_path):
    """None of --topics appeared: hdb_record wrote an empty bag with only an INFO line."""
    out = tmp_path / "run"
    with GraphProbe(domain) as probe:
        probe.node.create_publisher(String, "/silent", 10)  # a publisher that never publishes
        command = node_command("record", str(out), "--topics", "/absent", "/silent", "--duration", "3")
        assert group.run("hdb_record", command, 60) == 0
    log = group.log("hdb_record")
    assert re.search(
        r"WARN.*nothing recorded on /absent \(no publisher appeared\), /silent \(subscribed, no message came\)", log
    ), log
    assert read_messages(out) == []
    # rosbag2's own writer (rosbag2_cpp SequentialWriter::init_metadata) writes an empty bag's
    # starting_time as nanoseconds::max(), and rosbags does the same: the convention, kept.
    metadata = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["message_count"] == 0 and metadata["starting_time"]["nanoseconds_since_epoch"] == 2**63 - 1
