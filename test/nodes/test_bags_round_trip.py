"""hdb_record of an hdb_replay gives back the bag's messages and stamps; committed bags open with rosbags and mcap."""

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from hdb_collab.bags import bag_folders, read_messages, read_topics
from hdb_collab.live.processes import node_command
from test.nodes.conftest import BAGS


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
