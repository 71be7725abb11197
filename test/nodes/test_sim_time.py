"""The live nodes under ``use_sim_time:=true``, as when a bag is replayed with a ``/clock``."""

import re
import signal

import numpy as np
import pytest
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock

from hdb_collab.bags import bag_folders, read_messages
from hdb_collab.live.accounting import recogniser_counts, synthesiser_counts, unaccounted
from hdb_collab.live.conversions import NS
from hdb_collab.live.processes import node_command
from hdb_collab.nodes.probe import GraphProbe
from hdb_collab.nodes.replay import CLOCK_QOS, CLOCK_TOPIC
from test.nodes.conftest import BAGS, log_count, wait_for_log
from test.reliability.driver import Driver, header_stamp

SIM_TIME = ("--ros-args", "-p", "use_sim_time:=true")


@pytest.mark.parametrize("module", ["recogniser", "synthesiser", "sim_robot"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_node_on_sim_time_with_no_clock_stops_on_a_signal(module, sig, group, domain):
    """No /clock yet (the bag not playing) or any more (it ended): sim time stands still."""
    child = group.start(module, node_command(module, *SIM_TIME))
    wait_for_log(group, module, "ready")
    with Driver(domain) as driver:
        assert driver.set_parameters(f"hdb_{module}", {}) == []  # answered: the node is spinning
    child.send_signal(sig)
    assert child.wait(10) == 0, group.log(module)


def test_a_bag_replayed_with_its_clock_runs_the_pipeline_on_sim_time(gshape_model, group, domain, tmp_path):
    """``hdb_replay --clock`` without ``--restamp``, every node on ``use_sim_time``: the paths, stamped
    hours ago by the wall clock, are current on the bag's, and the robot follows them."""
    bag = bag_folders([BAGS / "GShape_JShape"])[6]
    group.start("hdb_recogniser", node_command("recogniser", *SIM_TIME, "-p", f"model_path:={gshape_model}"))
    group.start("hdb_synthesiser", node_command("synthesiser", *SIM_TIME))
    group.start("hdb_sim_robot", node_command("sim_robot", *SIM_TIME))
    group.start("hdb_record", node_command("record", str(tmp_path / "run"), "--topics", "/joint_trajectory"))
    with GraphProbe(domain) as probe:
        for topic, count in (("/clock", 3), ("/hdb/robot_path", 1), ("/joint_states", 2), ("/joint_trajectory", 2)):
            probe.wait_for_subscribers(topic, count)
    with Driver(domain) as driver:
        group.run("hdb_replay", node_command("replay", str(bag), "--topics", "/human/pose", "--clock"), timeout=120)
        # The last status, from the bag's last second (its timer runs on the bag's clock, now still).
        driver.wait_for(lambda: driver.status("hdb_synthesiser") is not None, 10, "the synthesiser's diagnostics")
        status = driver.status_values("hdb_synthesiser")
    for name in ("hdb_record", "hdb_recogniser", "hdb_synthesiser", "hdb_sim_robot"):
        assert group.stop(name) == 0, group.log(name)
    recogniser = recogniser_counts(group.log_path("hdb_recogniser").read_text())
    synthesiser = synthesiser_counts(group.log_path("hdb_synthesiser").read_text())
    assert unaccounted(recogniser) == 0 and recogniser["updates"] > 1000 and recogniser["published"] > 100, recogniser
    assert synthesiser["too_old"] == synthesiser["rejected"] == 0, synthesiser
    # A path the bag's first /clock tick outran (best effort, sent before every node was matched) can
    # find the sim robot not yet started: "no joint_states received yet", and no other refusal.
    refused = {key: int(value) for key, value in status.items() if key.startswith("no_start_")}
    assert set(refused) <= {"no_start_missing"} and sum(refused.values()) == synthesiser["no_start"], (
        status,
        synthesiser,
    )
    assert synthesiser["received"] == sum(
        synthesiser[name] for name in ("published", "superseded", "no_start", "unsent")
    ), synthesiser
    assert synthesiser["received"] == recogniser["published"]
    # The trajectories carry the bag's stamps, which the sim robot's clock reads as now.
    bag_span = [m.timestamp for m in read_messages(bag, ["/human/pose"])]
    trajectories = read_messages(tmp_path / "run", ["/joint_trajectory"])
    assert len(trajectories) == synthesiser["published"] > 100
    assert all(bag_span[0] <= header_stamp(t.data) <= bag_span[-1] for t in trajectories)
    assert "0 rejected" in group.log("hdb_sim_robot", 5)


def test_a_recording_on_sim_time_with_no_clock_ends_after_its_duration(group, tmp_path):
    """``hdb_record --duration`` on sim time (as ``ros2 bag record --use-sim-time``) with no /clock."""
    command = node_command("record", str(tmp_path / "run"), "--topics", "/joint_states", "--duration", "1", *SIM_TIME)
    assert group.run("hdb_record", command, timeout=30) == 0


def test_a_recording_on_sim_time_does_not_record_what_came_before_the_first_clock(group, domain, tmp_path):
    """Before the first /clock the node's clock reads 0: a message recorded so was stamped 0, and a
    replay then waited 1.7e9 s for the next one. It is dropped, and counted in the closing line: of
    five poses taken before the first /clock and five after it, the five after are recorded, at its time."""
    out = tmp_path / "run"
    group.start("hdb_record", node_command("record", str(out), "--topics", "/human/pose", *SIM_TIME))
    tick = Clock()
    tick.clock.sec = 1_700_000_000

    def said(recorded: int) -> str:  # the recorder's counts line, with the five before the clock
        return re.escape(f"recorded {recorded} messages so far (5 before the first /clock not recorded)")

    with Driver(domain) as driver:
        clock = driver.node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        driver.wait_for_subscribers(driver.pose_pub)  # the recorder has found the pose publisher
        driver.wait_for_subscribers(clock)
        for k in range(5):
            driver.pose(k, 0.0, 0.0)
        wait_for_log(group, "hdb_record", said(0))  # all five taken on its clock at 0
        driver.wait_for(  # best effort: a tick sent until one got through
            lambda: clock.publish(tick) or log_count(group, "hdb_record", "the first /clock came"),
            30,
            "the recorder's first /clock",
        )
        for k in range(5, 10):
            driver.pose(k, 0.0, 0.0)
        wait_for_log(group, "hdb_record", said(5))
    assert group.stop("hdb_record") == 0, group.log("hdb_record")
    recorded = read_messages(out)
    assert [header_stamp(m.data) for m in recorded] == [5, 6, 7, 8, 9], group.log("hdb_record")
    assert {m.timestamp for m in recorded} == {tick.clock.sec * NS}  # on the /clock time, none at 0
    closing = r"wrote 5 messages on \['/human/pose'\] to .* \(5 before the first /clock not recorded\)"
    assert re.search(closing, group.log("hdb_record")), group.log("hdb_record")


def test_a_path_before_the_first_clock_is_judged_on_the_clock_once_it_starts(group, domain):
    """A bag's first path can reach the synthesiser before the bag's /clock has: it waits for the
    clock instead of being refused as 1.7e9 s ahead of a clock reading 0."""
    group.start("hdb_synthesiser", node_command("synthesiser", *SIM_TIME))
    wait_for_log(group, "hdb_synthesiser", "ready")
    with Driver(domain) as driver:
        clock = driver.node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        driver.wait_for_subscribers(driver.path_pub)
        driver.wait_for_subscribers(clock)
        stamp = 1_700_000_000 * NS
        driver.path(["joint_1"], [0.0, 1.0], np.zeros((2, 1)), stamp_ns=stamp)
        assert driver.path_pub.wait_for_all_acked(Duration(seconds=10))  # the path is there, the clock not
        tick = Clock()
        tick.clock.sec = stamp // NS
        clock.publish(tick)  # best effort: it may need to be sent again
        driver.wait_for(
            lambda: clock.publish(tick) or "no joint_states received yet" in group.log("hdb_synthesiser"),
            20,
            "the path judged on the started clock",
        )
    assert group.stop("hdb_synthesiser") == 0
    counts = synthesiser_counts(group.log_path("hdb_synthesiser").read_text())
    assert counts["received"] == counts["no_start"] == 1 and counts["too_old"] == 0, counts
