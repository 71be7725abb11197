"""Bad human poses into a real hdb_recogniser process: each refused and counted, the node up, no update lost.

One recogniser runs for the whole module; the test's driver streams the left-out GShape demonstration
(stamped with the send time) and spoils it in one way per test. What the node did is read from
what it published, from ``/diagnostics`` and from its log.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from hdb_collab.core.stream import MAX_POSE_GAP
from hdb_collab.live.accounting import recogniser_counts, unaccounted
from hdb_collab.live.conversions import NS
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from hdb_collab.live.recognition import expected_updates
from test.nodes.conftest import until, wait_for_log
from test.reliability.driver import Driver, poses_heard, recogniser_idle

JOINTS = ["joint_1", "joint_2"]
UNHEARD = {"poses": 0}  # warm-up poses the recogniser never heard (sent before it had matched the driver)


@pytest.fixture(scope="module")
def rig(gshape, tmp_path_factory):
    logs = tmp_path_factory.mktemp("poses")
    with ros_domain() as domain, ProcessGroup(domain, logs) as group, Driver(domain) as driver:
        group.start("hdb_recogniser", node_command("recogniser", "--ros-args", "-p", f"model_path:={gshape.model}"))
        wait_for_log(group, "hdb_recogniser", "ready: model")
        driver.wait_for_subscribers(driver.pose_pub)
        driver.wait_for(lambda: driver.node.count_publishers("/hdb/robot_path") >= 1, what="recogniser's publisher")
        driver.joints(JOINTS, gshape.robot[0])

        def answered_warm_up() -> int:
            driver.stream(segment(gshape, 0, 40), gshape.period)
            return driver.count("/hdb/robot_path")

        # Warm up until answers arrive: both ends of both topics are matched (discovery can lag on a busy machine).
        assert until(answered_warm_up, 60, interval=0.2), group.log("hdb_recogniser")
        # The poses sent before the recogniser matched the driver were lost: from here on, every one is heard.
        UNHEARD["poses"] = driver.poses_sent - poses_heard(recogniser_idle(driver, driver.now_ns())[1])
        yield group, driver
        group.stop("hdb_recogniser")


def segment(gshape, start: int, count: int) -> np.ndarray:
    return gshape.human[start : start + count]


def paths_for(driver: Driver, stamps: list[int]) -> list:
    wanted = set(stamps)
    return [r for r in driver.since("/hdb/robot_path", 0) if r.stamp_ns in wanted]


def counters(driver: Driver, after_ns: int) -> dict[str, str]:
    """The recogniser's diagnostics published after ``after_ns`` (waits for the next one)."""
    driver.wait_for(lambda: driver.status("hdb_recogniser", after_ns) is not None, 10, "fresh diagnostics")
    return driver.status_values("hdb_recogniser", after_ns)


def changes(before: dict[str, str], after: dict[str, str]) -> dict[str, int]:
    """How much each integer counter of the diagnostics grew from ``before`` to ``after``."""
    return {k: int(after[k]) - int(before[k]) for k in before if before[k].lstrip("-").isdigit()}


def settled(driver: Driver) -> int:
    """Once the recogniser has processed every pose sent so far: when its diagnostics said so (``counters``
    of that time gives those diagnostics)."""
    return recogniser_idle(driver, 0, driver.poses_sent - UNHEARD["poses"])[0]


def level(driver: Driver, since_ns: int) -> bytes | None:
    status = driver.status("hdb_recogniser", since_ns)
    return None if status is None else status.level


def test_a_clean_stream_is_answered(rig, gshape):
    group, driver = rig
    stamps = driver.stream(segment(gshape, 0, 150), gshape.period)
    driver.wait_for(lambda: len(paths_for(driver, stamps)) >= 100, 10, "paths for the clean stream")


def test_nan_and_infinite_poses_are_refused_and_counted(rig, gshape, tally):
    group, driver = rig
    before = counters(driver, settled(driver))
    poses = segment(gshape, 150, 120).copy()
    poses[20:25, 0] = np.nan
    poses[60:65, 1] = np.inf
    stamps = driver.stream(poses, gshape.period)
    after = counters(driver, settled(driver))
    assert int(after["poses_rejected_NaN_or_infinite"]) - int(before.get("poses_rejected_NaN_or_infinite", 0)) == 10
    assert len(paths_for(driver, stamps)) >= 40  # the good poses around them still answered
    assert not paths_for(driver, stamps[20:25] + stamps[60:65])
    assert re.search(r"human/pose ignored: sample contains NaN or infinite values", group.log("hdb_recogniser", 200))
    assert group.alive("hdb_recogniser")
    tally.bad_input("pose: NaN coordinates", 5)
    tally.bad_input("pose: infinite coordinates", 5)


def test_finite_poses_too_far_to_compare_are_refused_and_counted_and_the_poses_after_them_answered(rig, gshape, tally):
    """1e200 is finite, but its squared distance overflows: the method refused it after the stream had
    taken it, the error ended the batch as a worker failure, and the next poses overflowed too."""
    group, driver = rig
    before = counters(driver, settled(driver))
    poses = segment(gshape, 150, 120).copy()
    poses[[30, 70], 0] = 1e200
    stamps = driver.stream(poses, gshape.period)
    driver.wait_for(lambda: len(paths_for(driver, stamps[72:])) >= 30, 10, "answers after the far poses")
    after = counters(driver, settled(driver))
    assert int(after["poses_rejected_by_method"]) - int(before.get("poses_rejected_by_method", 0)) == 2
    assert after["worker_failures"] == before["worker_failures"]
    assert not paths_for(driver, [stamps[30], stamps[70]])
    assert "human/pose ignored: the method refuses the human state: human state is too far" in group.log(
        "hdb_recogniser", 200
    )
    tally.bad_input("pose: finite but too far to compare (overflow)", 2)


def test_poses_in_another_frame_are_refused(rig, gshape, tally):
    group, driver = rig
    before = counters(driver, settled(driver))
    stamps = driver.stream(segment(gshape, 270, 30), gshape.period, frame_id="camera")
    after = counters(driver, settled(driver))
    assert int(after["poses_wrong_frame"]) - int(before["poses_wrong_frame"]) == 30
    assert after["frame_id"] == "world" and not paths_for(driver, stamps)
    assert "human/pose ignored: frame_id 'camera', the model's is 'world'" in group.log("hdb_recogniser", 200)
    tally.bad_input("pose: frame_id other than the model's", 30)


def test_stamps_going_backwards_are_refused(rig, gshape, tally):
    group, driver = rig
    newest = driver.stream(segment(gshape, 300, 40), gshape.period)[-1]
    before = counters(driver, settled(driver))
    step = round(gshape.period * NS)  # a reordering: back by one to four periods, within the gap bound
    stamps = driver.stream(segment(gshape, 340, 10), gshape.period, stamps=lambda k, now: newest - (1 + k % 4) * step)
    after = counters(driver, settled(driver))
    assert int(after["poses_rejected_backwards"]) - int(before.get("poses_rejected_backwards", 0)) == 10
    assert after["clock_jumps_backwards"] == before["clock_jumps_backwards"]
    assert not paths_for(driver, stamps)
    assert "is earlier than the previous one" in group.log("hdb_recogniser", 200)
    stamps = driver.stream(segment(gshape, 350, 60), gshape.period)
    driver.wait_for(lambda: len(paths_for(driver, stamps)) >= 40, 10, "answers after the backwards stamps")
    tally.bad_input("pose: stamps going backwards", 10)


def test_a_clock_jumping_back_restarts_the_window_and_is_answered(rig, gshape, tally):
    """A tracker restart, ``hdb_replay --loop`` without ``--restamp``, a sim-time reset: a new clock, not late poses."""
    group, driver = rig
    before = counters(driver, settled(driver))
    began = driver.now_ns()
    stamps = driver.stream(segment(gshape, 300, 80), gshape.period, stamps=lambda k, now: now - 60 * NS)
    driver.wait_for(lambda: len(paths_for(driver, stamps)) >= 50, 10, "answers on the clock 60 s behind")
    after = counters(driver, settled(driver))
    assert int(after["clock_jumps_backwards"]) - int(before["clock_jumps_backwards"]) == 1
    assert int(after["poses_rejected"]) == int(before["poses_rejected"])
    assert driver.status("hdb_recogniser", began).level == DiagnosticStatus.OK
    assert re.search(r"human/pose stamps jumped back \d+\.\d{3} s", group.log("hdb_recogniser", 300))
    stamps = driver.stream(segment(gshape, 380, 60), gshape.period)  # and forward again to the real clock
    driver.wait_for(lambda: len(paths_for(driver, stamps)) >= 40, 10, "answers back on the real clock")
    tally.bad_input("pose: clock jumping back 60 s (window restarted)")


def test_a_burst_of_identical_stamps_gives_no_extra_update(rig, gshape, tally):
    group, driver = rig
    before = counters(driver, settled(driver))
    same = driver.now_ns()
    stamps = driver.stream(segment(gshape, 410, 50), gshape.period / 10, stamps=lambda k, now: same)
    after = counters(driver, settled(driver))
    assert int(after["poses_repeated_stamp"]) - int(before["poses_repeated_stamp"]) == 49
    assert int(after["window_updates"]) - int(before["window_updates"]) <= 1
    assert len(paths_for(driver, stamps[:1])) <= 1
    tally.bad_input("pose: burst of identical stamps", 49)


def test_a_gap_restarts_the_window_instead_of_bridging_it(rig, gshape, tally):
    group, driver = rig
    driver.stream(segment(gshape, 460, 60), gshape.period)
    before = counters(driver, settled(driver))
    time.sleep(2 * MAX_POSE_GAP)  # the tracker lost the person for twice max_pose_gap
    stamps = driver.stream(segment(gshape, 540, 60), gshape.period, steady=True)
    after = counters(driver, settled(driver))
    assert int(after["window_restarts"]) - int(before["window_restarts"]) == 1
    # The window refills from the first pose after the gap: that pose only starts the stream (a bridged
    # window would have answered it), and only poses that fill a fresh window are answered.
    fresh = set(np.asarray(stamps)[expected_updates(np.asarray(stamps), gshape.period, 4)].tolist())
    answered = {r.stamp_ns for r in paths_for(driver, stamps)}
    assert stamps[0] not in answered and answered <= fresh
    driver.wait_for(lambda: len(paths_for(driver, stamps)) >= 20, 10, "answers after the gap")
    assert "a gap in human/pose restarted the window" in group.log("hdb_recogniser", 200)
    tally.bad_input("pose: gap longer than max_pose_gap (window restarted)")


def at_rate(gshape, start: int, seconds: float, rate: float) -> np.ndarray:
    """The left-out movement from sample ``start`` as a tracker at ``rate`` Hz sees it."""
    return gshape.human[start + np.round(np.arange(0, seconds, 1 / rate) / gshape.period).astype(int)]


def test_a_30_hz_camera_tracker_is_answered(rig, gshape):
    """Poses 33 ms apart, 5.6 model periods: bridged (the gap bound is in seconds), one answer per pose."""
    group, driver = rig
    before = counters(driver, settled(driver))
    stamps = driver.stream(at_rate(gshape, 100, 2.0, 30), gshape.period, rate=30, steady=True)
    driver.wait_for(lambda: len(paths_for(driver, stamps)) >= 50, 10, "answers to a 30 Hz tracker")
    after = counters(driver, settled(driver))
    assert int(after["window_restarts"]) - int(before["window_restarts"]) == 1  # the pause before only
    assert after["window_restarts_in_a_row"] == "0"


def test_a_tracker_too_slow_to_answer_is_told_why(rig, gshape, tally):
    """Poses further apart than max_pose_gap: every one restarts the window; /diagnostics says so (WARN)."""
    group, driver = rig
    began = driver.now_ns()
    stamps = driver.stream(at_rate(gshape, 100, 2.0, 4), gshape.period, rate=4, steady=True)
    driver.wait_for(lambda: level(driver, began) == DiagnosticStatus.WARN, 10, "a warning about the slow poses")
    status = driver.status("hdb_recogniser", began)
    assert "every pose restarts the window" in status.message and "max_pose_gap" in status.message, status.message
    assert int(driver.status_values("hdb_recogniser", began)["window_restarts_in_a_row"]) >= 3
    assert not paths_for(driver, stamps)
    assert re.search(
        r"no answers: every pose restarts the window \(\d+ in a row: poses 0\.250 s apart",
        group.log("hdb_recogniser", 200),
    )
    began = driver.now_ns()
    stamps = driver.stream(segment(gshape, 200, 60), gshape.period)
    driver.wait_for(lambda: len(paths_for(driver, stamps)) >= 40, 10, "answers at the model's rate again")
    driver.wait_for(lambda: level(driver, began) == DiagnosticStatus.OK, 10, "diagnostics back to OK")
    tally.bad_input("pose: tracker slower than max_pose_gap (told, WARN)")


@pytest.mark.parametrize(
    ("velocities", "gripper"),
    [(None, False), ([np.nan, np.nan], False), (None, True)],
    ids=["no velocities", "NaN velocities", "a gripper publishing apart, last"],
)
def test_a_pose_far_outside_the_demonstrations_sends_one_hold_and_reports_low_confidence(
    rig, gshape, tally, velocities, gripper
):
    """Drivers that do not measure velocity publish NaN, and a gripper's driver may publish its own
    joint_states: the arm's positions are known either way, and the hold is sent (it was not)."""
    group, driver = rig

    def robot_speaks() -> None:
        driver.joints(JOINTS, [1.5, -2.5], velocities)
        if gripper:
            driver.joints(["gripper"], [0.02])

    robot_speaks()
    driver.stream(segment(gshape, 600, 40), gshape.period)
    before = counters(driver, settled(driver))
    span = np.ptp(gshape.human, axis=0)
    far = segment(gshape, 640, 100) + 3 * span
    robot_speaks()
    began = driver.now_ns()
    stamps = driver.stream(far, gshape.period, steady=True)  # one restart only: the pause before
    driver.wait_for(lambda: level(driver, began) == DiagnosticStatus.WARN, 10, "a low-confidence warning")
    assert "low confidence" in driver.status("hdb_recogniser", began).message
    after = counters(driver, settled(driver))
    delta = changes(before, after)
    # One restart (the pause before the stream), then every window update withheld, superseded or
    # answered while the window still held states near the demonstrations; none lost.
    assert delta["poses_received"] >= 90 and delta["window_restarts"] == 1, delta
    assert (
        delta["window_updates"]
        == delta["withheld_low_confidence"] + delta["superseded_newest_wins"] + delta["paths_published"]
    ), delta
    assert delta["paths_published"] <= 4 and delta["holds_sent"] == 1, delta
    answered = paths_for(driver, stamps)
    holds = [r for r in answered if np.ptp(r.trajectory()[2], axis=0).max() == 0]
    assert len(holds) == 1 and np.allclose(holds[0].trajectory()[2][0], [1.5, -2.5])
    assert len(answered) - len(holds) <= 4  # only while the window still held states near the demonstrations
    assert "low confidence: hold sent" in group.log("hdb_recogniser", 300)
    assert "cannot be executed by this robot" not in group.log("hdb_recogniser", 300)
    # Back near the demonstrations: answered again, every update withheld no more, and the diagnostics
    # say OK. How many updates a newer pose supersedes depends on the machine's load (a count of
    # answers, 50 of 80, failed once beside another test run), so answered-or-superseded is asked.
    before = counters(driver, settled(driver))
    began = driver.now_ns()
    stamps = driver.stream(segment(gshape, 740, 80), gshape.period)
    driver.wait_for(lambda: paths_for(driver, stamps), 10, "answers once the person is back")
    driver.wait_for(lambda: level(driver, began) == DiagnosticStatus.OK, 10, "diagnostics back to OK")
    delta = changes(before, counters(driver, settled(driver)))
    assert delta["poses_received"] >= 70 and delta["withheld_low_confidence"] == 0 and delta["holds_sent"] == 0, delta
    assert delta["window_updates"] == delta["superseded_newest_wins"] + delta["paths_published"] > 0, delta
    tally.bad_input("pose: far outside the demonstrated space (hold, low confidence)")


def test_predictions_without_the_robots_state_and_unreadable_joint_states_are_counted(rig, gshape, tally):
    """With NaN joint positions, or positions beyond any joint's, every answer is made for a robot at the
    demonstrations' mean start; that was a throttled warning only, and an unreadable joint_states
    message was counted nowhere."""
    group, driver = rig
    try:
        for positions, answered_without in (([1.5, -2.5], False), ([np.nan, -2.5], True), ([1e200, -2.5], True)):
            driver.keep_joints(JOINTS, positions)
            driver.stream(segment(gshape, 300, 10), gshape.period)
            before = counters(driver, settled(driver))
            stamps = driver.stream(segment(gshape, 310, 60), gshape.period)
            driver.wait_for(lambda stamps=stamps: len(paths_for(driver, stamps)) >= 30, 10, "answers")
            after = counters(driver, settled(driver))
            delta = changes(before, after)
            made = delta["paths_published"] + delta["withheld_low_confidence"] + delta["prediction_failures"]
            assert made >= 30 and delta["predictions_without_robot_state"] == (made if answered_without else 0), delta
        assert "joint_1 position 1e+200 is beyond" in group.log("hdb_recogniser", 300)
        before = counters(driver, settled(driver))
        sent = driver.now_ns()
        driver.joints(["joint_1", "joint_1"], [0.0, 2.0])
        driver.joints(JOINTS, [0.0])
        rejected = int(before["joint_states_rejected"])
        after = driver.wait_for_status(
            "hdb_recogniser", lambda v: int(v["joint_states_rejected"]) >= rejected + 2, sent, 10, "2 rejected"
        )[1]
        assert int(after["joint_states_rejected"]) == rejected + 2, after
    finally:
        driver.keep_joints(None)
    tally.bad_input("robot: NaN, huge or unreadable joint_states at the recogniser (counted)")


def test_a_cost_hovering_at_max_cost_sends_one_hold(rig, gshape, tally):
    """A person standing still alternately just above and just below max_cost: one hold, not one per flip."""
    group, driver = rig
    span, rest = np.ptp(gshape.human, axis=0), gshape.human[300]

    def still(share: float, count: int) -> np.ndarray:
        return np.tile(rest + share * span, (count, 1))

    driver.keep_joints(JOINTS, [1.5, -2.5])
    try:
        cost = {}
        for share in (1.0, 1.1):
            driver.stream(still(share, 30), gshape.period, steady=True)
            cost[share] = float(counters(driver, settled(driver))["last_cost_per_state"])
        assert cost[1.0] * 1.02 < cost[1.1] < cost[1.0] * 1.4, cost  # both within the band the test needs
        hover = (cost[1.0] + cost[1.1]) / 2  # the lower cost is above REGAIN (0.8) of it
        assert all(r.successful for r in driver.set_parameters("hdb_recogniser", {"max_cost": hover}))
        before = counters(driver, settled(driver))
        began = driver.now_ns()
        blocks = np.concatenate([still(1.1 if k % 2 == 0 else 1.0, 25) for k in range(6)])
        driver.stream(blocks, gshape.period, steady=True)
        after = counters(driver, settled(driver))
        delta = changes(before, after)
        assert delta["holds_sent"] == 1 and delta["paths_published"] == 0, delta
        assert delta["withheld_low_confidence"] >= 100, delta
        assert level(driver, began) == DiagnosticStatus.WARN
        assert "confident again at" in driver.status("hdb_recogniser", began).message
    finally:
        driver.keep_joints(None)
        driver.set_parameters("hdb_recogniser", {"max_cost": 3.0})
    tally.bad_input("pose: recognition cost hovering at max_cost (one hold)")


def test_nothing_was_lost_and_the_node_stayed_up(rig, tally):
    group, driver = rig
    assert group.alive("hdb_recogniser")
    assert group.stop("hdb_recogniser") == 0
    counts = recogniser_counts(group.log("hdb_recogniser", 50))
    lost = unaccounted(counts)
    tally.lost("recogniser window updates neither answered, superseded nor withheld", lost)
    assert counts["failed"] == 0
