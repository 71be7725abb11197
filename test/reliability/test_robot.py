"""A real hdb_synthesiser process fed bad robot state and paths: no trajectory from an unknown start, none unsafe.

The driver plays the recogniser (paths on ``hdb/robot_path``) and the robot (``joint_states``); what
the synthesiser sent, refused and why is read from ``joint_trajectory`` and ``/diagnostics``.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from hdb_collab.live.accounting import synthesiser_counts
from hdb_collab.live.controller import JointLimits
from hdb_collab.live.conversions import NS
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from hdb_collab.live.safety import SafetyConfig, safety_problems
from test.nodes.conftest import log_count, wait_for_log
from test.reliability.driver import Driver

JOINTS = ["joint_1", "joint_2"]
LIMITS = JointLimits(tuple(JOINTS), (-10.0, -10.0), (10.0, 10.0), (5.0, 5.0))
PARAMETERS = [
    "-p",
    "limit_joint_names:=[joint_1, joint_2]",
    "-p",
    "position_min:=[-10.0, -10.0]",
    "-p",
    "position_max:=[10.0, 10.0]",
    "-p",
    "max_velocity:=[5.0, 5.0]",
    "-p",
    "diagnostics_period:=0.2",
]
PATH = (JOINTS, [0.0, 0.5, 1.0], np.array([[0.0, 0.0], [2.0, 1.0], [3.0, 3.0]]))


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    logs = tmp_path_factory.mktemp("robot")
    with ros_domain() as domain, ProcessGroup(domain, logs) as group, Driver(domain) as driver:
        group.start("hdb_synthesiser", node_command("synthesiser", "--ros-args", *PARAMETERS))
        wait_for_log(group, "hdb_synthesiser", "ready: limits")
        driver.wait_for_subscribers(driver.path_pub)
        driver.wait_for_subscribers(driver.joint_pub)
        driver.wait_for(lambda: driver.node.count_publishers("/joint_trajectory") >= 1, what="synthesiser's publisher")
        yield group, driver


def values(driver: Driver) -> dict[str, str]:
    """Diagnostics published after now (waits for the next one)."""
    after = driver.now_ns()
    driver.wait_for(lambda: driver.status("hdb_synthesiser", after) is not None, 10, "fresh diagnostics")
    return driver.status_values("hdb_synthesiser", after)


def send_path(driver: Driver, path=PATH) -> int:
    """Send a path; returns its stamp once the synthesiser has had time to answer it."""
    stamp = driver.path(*path)
    time.sleep(0.4)
    return stamp


def answered(driver: Driver, stamp: int) -> list:
    return [r for r in driver.since("/joint_trajectory", 0) if r.stamp_ns == stamp]


def refused_for(driver: Driver, kind: str, text: str) -> None:
    before = int(values(driver).get(f"no_start_{kind}", 0))
    stamp = send_path(driver)
    after = values(driver)
    assert int(after[f"no_start_{kind}"]) == before + 1, after
    assert text in after["last_problem"], after["last_problem"]
    assert not answered(driver, stamp)


def test_no_joint_states_no_trajectory(rig, tally):
    group, driver = rig
    refused_for(driver, "missing", "no joint_states received yet")
    status = driver.status("hdb_synthesiser")
    assert status.level == DiagnosticStatus.WARN and "no trajectory from an unknown start" in status.message
    tally.bad_input("robot: joint_states missing")


def test_joint_states_without_the_paths_joints_no_trajectory(rig, tally):
    group, driver = rig
    driver.joints(["shoulder", "elbow"], [0.0, 0.0])
    time.sleep(0.1)
    refused_for(driver, "joints_missing", "joint(s) ['joint_1', 'joint_2'] missing")
    tally.bad_input("robot: joint_states without the model's joints")


def test_stale_joint_states_no_trajectory(rig, tally):
    group, driver = rig
    driver.joints(JOINTS, [0.0, 0.0])
    time.sleep(1.0)  # max_joint_state_age is 0.5 s
    refused_for(driver, "stale", "joint_states is stale")
    tally.bad_input("robot: joint_states stale")


def test_non_finite_joint_states_no_trajectory(rig, tally):
    group, driver = rig
    driver.joints(JOINTS, [float("nan"), 0.0])
    time.sleep(0.1)
    refused_for(driver, "not_finite", "non-finite positions")
    tally.bad_input("robot: joint_states with NaN")


def test_a_fresh_joint_state_gives_a_safe_trajectory_clamped_into_the_limits(rig, tally):
    group, driver = rig
    driver.keep_joints(JOINTS, [1.0, -1.0])
    time.sleep(0.1)
    far = (JOINTS, [0.0, 0.3, 0.6], np.array([[1.0, -1.0], [15.0, -14.0], [25.0, -30.0]]))  # beyond limits, fast
    stamp = send_path(driver, far)
    driver.wait_for(lambda: answered(driver, stamp), 10, "a trajectory")
    names, times, positions, velocities = answered(driver, stamp)[0].trajectory()
    assert names == JOINTS
    assert safety_problems(names, times, positions, velocities, np.array([1.0, -1.0]), SafetyConfig(LIMITS)) == []
    assert positions.max() <= 10.0 and positions.min() >= -10.0 and np.abs(velocities).max() <= 5.0 + 1e-6
    tally.bad_input("robot: path beyond the position and speed limits (clamped)")


def test_an_arm_and_a_gripper_publishing_apart_on_joint_states_make_one_robot(rig, tally):
    """The newest message was the robot's state: with a gripper's driver speaking last, the arm's
    joints were missing and no trajectory was made."""
    group, driver = rig
    driver.keep_joints(JOINTS, [1.0, -1.0], rate=20.0)  # as the tests around it leave the robot
    stop = threading.Event()

    def gripper() -> None:
        while not stop.wait(0.002):
            driver.joints(["gripper"], [0.02])

    thread = threading.Thread(target=gripper, daemon=True)
    thread.start()
    try:
        before = values(driver)
        stamps = [send_path(driver) for _ in range(5)]
        after = values(driver)
    finally:
        stop.set()
        thread.join()
    assert all(answered(driver, stamp) for stamp in stamps), after["last_problem"]
    missing = "no_start_joints_missing"
    assert int(after.get(missing, 0)) == int(before.get(missing, 0)), after
    tally.bad_input("robot: an arm and a gripper publishing apart on joint_states")


def test_an_unreadable_joint_state_is_counted_and_the_one_before_kept(rig, tally):
    """A JointState naming a joint twice or with fewer positions than names was refused with a
    warning but counted nowhere on /diagnostics."""
    group, driver = rig
    driver.keep_joints(JOINTS, [1.0, -1.0], rate=20.0)
    before = values(driver)
    driver.joints(["joint_1", "joint_1"], [0.0, 2.0])
    driver.joints(JOINTS, [0.0])
    after = values(driver)
    assert int(after["joint_states_rejected"]) == int(before["joint_states_rejected"]) + 2, after
    assert "a joint_states message not used" in after["last_problem"], after["last_problem"]
    stamp = send_path(driver)
    assert answered(driver, stamp)  # from the robot's joints as they were
    assert np.allclose(answered(driver, stamp)[0].trajectory()[2][0], [1.0, -1.0], atol=0.05)
    tally.bad_input("robot: unreadable joint_states (counted, the one before kept)")


def test_a_malformed_path_is_refused(rig, tally):
    group, driver = rig
    before = int(values(driver)["malformed_paths"])
    stamp = send_path(driver, (JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [np.nan, 1.0]])))
    assert int(values(driver)["malformed_paths"]) == before + 1 and not answered(driver, stamp)
    stamp = send_path(driver, (JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [1.0, 1.0]])))
    driver.wait_for(lambda: answered(driver, stamp), 10, "a trajectory after the malformed path")
    tally.bad_input("robot: path with NaN points")


@pytest.mark.parametrize(
    ("what", "path", "reason"),
    [
        ("too long", (JOINTS, [0.0, 1000.0], np.array([[0.0, 0.0], [0.05, 0.0]])), "ends 1000 s after its stamp"),
        ("without joint names", ([], [0.0, 0.5], np.zeros((2, 0))), "the path has no joint names"),
        (
            "with a joint twice",
            (["joint_1"] * 2, [0.0, 0.5], np.zeros((2, 2))),
            "joint names repeat 'joint_1': ['joint_1', ",
        ),
        ("due before its stamp", (JOINTS, [-0.5, 0.5], np.zeros((2, 2))), "negative time_from_start (-0.5 s)"),
        (  # finite, but time scaling overflowed on it (worker_failures 1, nothing logged or counted)
            "beyond any joint's",
            (JOINTS, [0.0, 1.0], np.array([[0.0, 0.0], [1e200, 0.0]])),
            "joint_1 position 1e+200 at point 1 is beyond ±1e+09",
        ),
    ],
)
def test_a_path_too_long_due_before_its_stamp_huge_or_without_distinct_joints_is_malformed(
    rig, tally, what, path, reason
):
    group, driver = rig
    driver.keep_joints(JOINTS, [0.0, 0.0])
    before = values(driver)
    stamp = send_path(driver, path)
    after = values(driver)
    assert int(after["malformed_paths"]) == int(before["malformed_paths"]) + 1, after
    assert int(after["refused_unsafe"]) == int(before["refused_unsafe"])
    assert after["worker_failures"] == "0", after
    assert reason in after["last_problem"] and not answered(driver, stamp), after["last_problem"]
    tally.bad_input(f"robot: path {what}")


def test_in_refuse_mode_a_path_beyond_the_limits_is_refused(rig, tally):
    group, driver = rig
    (result,) = driver.set_parameters("hdb_synthesiser", {"limit_mode": "refuse"})
    assert result.successful, result.reason
    before = int(values(driver)["refused_unsafe"])
    stamp = send_path(driver, (JOINTS, [0.0, 1.0], np.array([[1.0, -1.0], [12.0, -1.0]])))
    after = values(driver)
    assert int(after["refused_unsafe"]) == before + 1 and not answered(driver, stamp)
    assert "joint_1 position" in after["last_problem"] and "outside [-10, 10]" in after["last_problem"]
    (result,) = driver.set_parameters("hdb_synthesiser", {"limit_mode": "clamp"})
    assert result.successful
    tally.bad_input("robot: path beyond the limits (refused in refuse mode)")


def test_a_start_outside_the_limits_would_jump_and_is_refused(rig, tally):
    group, driver = rig
    driver.keep_joints(JOINTS, [12.0, 0.0])  # the robot is beyond position_max: clipping would jump 2
    time.sleep(0.1)
    before = int(values(driver)["refused_unsafe"])
    stamp = driver.path(JOINTS, [0.0, 1.0], np.array([[12.0, 0.0], [5.0, 0.0]]))
    time.sleep(0.4)
    after = values(driver)
    assert int(after["refused_unsafe"]) == before + 1 and not answered(driver, stamp)
    assert "joint_1 first point 10 jumps 2 from the current 12" in after["last_problem"], after["last_problem"]
    tally.bad_input("robot: first point would jump from the current joints")


def test_a_joint_state_beyond_any_joints_no_trajectory(rig, tally):
    """A velocity of 1e160 is finite: squared in time scaling it raised OverflowError (worker_failures 1)."""
    group, driver = rig
    driver.keep_joints(None)
    driver.joints(JOINTS, [0.0, 0.0], [1e160, 0.0])
    time.sleep(0.1)
    refused_for(driver, "unsafe", "joint_1 velocity 1e+160 is beyond ±1e+09")
    assert values(driver)["worker_failures"] == "0"
    tally.bad_input("robot: joint_states velocity beyond any joint's")


def test_a_joint_velocity_over_its_limit_is_clipped_or_refused(rig, tally):
    """Moved on at a 50 rad/s spike (limit 5) for 0.1 s, the first point was 5 rad from the joints."""
    group, driver = rig
    driver.keep_joints(None)
    before = int(values(driver).get("start_velocities_clipped", 0))
    driver.joints(JOINTS, [0.0, 0.0], [50.0, 0.0], stamp_ns=driver.now_ns() - NS // 10)
    time.sleep(0.05)
    stamp = driver.path(JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [0.1, 0.0]]))
    driver.wait_for(lambda: answered(driver, stamp), 10, "a trajectory")
    positions = answered(driver, stamp)[0].trajectory()[2]
    assert np.abs(positions[0]).max() <= 0.1 + 5.0 * 0.1 + 1e-9, positions[0]  # max_start_step + 5 rad/s for 0.1 s
    after = values(driver)
    assert int(after["start_velocities_clipped"]) == before + 1, after
    assert "joint_1 velocity 50 over its limit 5: clipped" in after["last_problem"], after["last_problem"]
    (result,) = driver.set_parameters("hdb_synthesiser", {"limit_mode": "refuse"})
    assert result.successful, result.reason
    driver.joints(JOINTS, [0.0, 0.0], [50.0, 0.0])
    time.sleep(0.05)
    refused_for(driver, "unsafe", "joint_1 velocity 50 over its limit 5 (limit_mode refuse)")
    (result,) = driver.set_parameters("hdb_synthesiser", {"limit_mode": "clamp"})
    assert result.successful, result.reason
    tally.bad_input("robot: joint_states velocity over its limit (clipped; refused in refuse mode)")


def test_min_publish_period_set_back_applies_at_once(rig):
    """Set to 600 s and back to 0, no trajectory came for the 600 s: the worker slept out the old period."""
    group, driver = rig
    driver.keep_joints(JOINTS, [0.0, 0.0])
    time.sleep(0.1)
    small = (JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [0.3, 0.3]]))
    driver.wait_for(lambda: answered(driver, send_path(driver, small)), 10, "a trajectory")
    (result,) = driver.set_parameters("hdb_synthesiser", {"min_publish_period": 600.0})
    assert result.successful, result.reason
    assert not answered(driver, send_path(driver, small))  # within 600 s of the last one
    (result,) = driver.set_parameters("hdb_synthesiser", {"min_publish_period": 0.0})
    assert result.successful, result.reason
    stamp = driver.path(*small)
    driver.wait_for(lambda: answered(driver, stamp), 3, "a trajectory once min_publish_period is 0 again")


def test_every_trajectory_sent_was_safe_and_the_node_stayed_up(rig, tally):
    group, driver = rig
    driver.keep_joints(None)
    assert group.alive("hdb_synthesiser")
    assert group.stop("hdb_synthesiser") == 0
    counts = synthesiser_counts(group.log("hdb_synthesiser", 30))
    sent = driver.since("/joint_trajectory", 0)
    assert counts["published"] == len(sent) >= 2
    assert log_count(group, "hdb_synthesiser", "no speed limit") == 0  # every joint is limited
    for received in sent:
        names, times, positions, velocities = received.trajectory()
        assert np.all(np.isfinite(positions)) and np.all(np.diff(times) > 0) and np.all(velocities[-1] == 0)
        assert positions.max() <= 10.0 and np.abs(velocities).max() <= 5.0 + 1e-6
