"""A real hdb_synthesiser process fed bad robot state and paths: no trajectory from an unknown start, none unsafe.

The driver plays the recogniser (paths on ``hdb/robot_path``) and the robot (``joint_states``); what
the synthesiser sent, refused and why is read from ``joint_trajectory`` and ``/diagnostics``.
"""

from __future__ import annotations

import re
import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from hdb_collab.live.accounting import synthesiser_counts
from hdb_collab.live.controller import JointLimits
from hdb_collab.live.conversions import NS
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from hdb_collab.live.safety import SafetyConfig, safety_problems
from test.nodes.conftest import log_count, until, wait_for_log
from test.reliability.driver import Driver, values_of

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


def answered(driver: Driver, stamp: int) -> list:
    return [r for r in driver.since("/joint_trajectory", 0) if r.stamp_ns == stamp]


def send_answered(driver: Driver, path=PATH) -> int:
    """Send a path; returns its stamp once its trajectory has arrived."""
    stamp = driver.path(*path)
    driver.wait_for(lambda: answered(driver, stamp), 10, "a trajectory for the path")
    return stamp


def counted(driver: Driver, key: str, before: int, since_ns: int) -> dict[str, str]:
    """The first diagnostics after ``since_ns`` whose counter ``key`` is above ``before`` (waits for it)."""

    def rose(values: dict[str, str]) -> bool:
        return int(values.get(key, 0)) > before

    return driver.wait_for_status("hdb_synthesiser", rose, since_ns, 10, f"{key} to rise above {before}")[1]


def refused_for(driver: Driver, kind: str, text: str) -> None:
    key = f"no_start_{kind}"
    before = int(values(driver).get(key, 0))
    stamp = driver.path(*PATH)
    after = counted(driver, key, before, stamp)
    assert int(after[key]) == before + 1, after
    assert text in after["last_problem"], after["last_problem"]
    assert not answered(driver, stamp)


# Joint states and paths are separate topics, in no order: a path sent just after a joint state may
# be synthesised before the joint state is taken. The synthesiser's diagnostics give no count or value
# of joint states, only the newest one's age at their header stamp ("newest 0.03 s ago", to 10 ms):
# when it arrived, to within 5 ms. The tests wait for an arrival after they sent, and send the state
# they need as a stream (``keep_joints``), as a robot does: the newest is then theirs whichever message
# of it was seen, and it cannot go stale while a loaded machine is slow to answer.
NEWEST = re.compile(r"newest (\d+\.\d+) s ago")
ROUNDING = NS // 200


def newest_arrival(status: tuple[int, int, DiagnosticStatus]) -> int | None:
    """When the synthesiser's newest joint state arrived (its clock, ±5 ms), from one of ``driver.statuses``."""
    _, stamp, diagnostic = status
    age = NEWEST.fullmatch(values_of(diagnostic)["joint_state"])
    return None if age is None else stamp - round(float(age[1]) * NS)


def joints_taken(driver: Driver, sent_ns: int) -> None:
    """Wait until the synthesiser has taken a joint state that arrived after ``sent_ns``."""

    def taken() -> bool:
        found = driver.statuses("hdb_synthesiser", sent_ns)
        arrival = newest_arrival(found[-1]) if found else None
        return arrival is not None and arrival >= sent_ns - ROUNDING

    driver.wait_for(taken, 10, "the synthesiser taking the joint state")


def keep_joints(driver: Driver, names, positions, rate: float = 50.0, **state) -> None:
    """``driver.keep_joints``, then wait until the synthesiser has taken one of the new stream's states
    (timed after the old stream has stopped: what arrives later is the new stream's)."""
    driver.keep_joints(names, positions, rate, **state)
    joints_taken(driver, driver.now_ns())


def send_joints(driver: Driver, names, positions) -> None:
    """Send one joint state (no stream) and wait until the synthesiser has taken it: first until none
    has arrived there for 0.05 s, so that an arrival after the send is this one's, not an earlier
    stream's still on its way."""

    def quiet() -> bool:
        found = driver.statuses("hdb_synthesiser", asked)
        if not found:
            return False
        arrival = newest_arrival(found[-1])
        return arrival is None or arrival <= found[-1][1] - NS // 20

    driver.keep_joints(None)
    asked = driver.now_ns()
    driver.wait_for(quiet, 10, "no joint state arriving at the synthesiser")
    sent = driver.now_ns()
    driver.joints(names, positions)
    joints_taken(driver, sent)


def test_no_joint_states_no_trajectory(rig, tally):
    group, driver = rig
    refused_for(driver, "missing", "no joint_states received yet")
    status = driver.status("hdb_synthesiser")
    assert status.level == DiagnosticStatus.WARN and "no trajectory from an unknown start" in status.message
    tally.bad_input("robot: joint_states missing")


def test_joint_states_without_the_paths_joints_no_trajectory(rig, tally):
    group, driver = rig
    keep_joints(driver, ["shoulder", "elbow"], [0.0, 0.0])
    refused_for(driver, "joints_missing", "joint(s) ['joint_1', 'joint_2'] missing")
    tally.bad_input("robot: joint_states without the model's joints")


def test_stale_joint_states_no_trajectory(rig, tally):
    group, driver = rig
    send_joints(driver, JOINTS, [0.0, 0.0])

    def stale(values: dict[str, str]) -> bool:  # max_joint_state_age is 0.5 s: as the synthesiser says
        age = NEWEST.fullmatch(values["joint_state"])
        return age is not None and float(age[1]) > 0.5

    driver.wait_for_status("hdb_synthesiser", stale, driver.now_ns(), 10, "the joint state stale")
    refused_for(driver, "stale", "joint_states is stale")
    tally.bad_input("robot: joint_states stale")


def test_non_finite_joint_states_no_trajectory(rig, tally):
    group, driver = rig
    keep_joints(driver, JOINTS, [float("nan"), 0.0])
    refused_for(driver, "not_finite", "non-finite positions")
    tally.bad_input("robot: joint_states with NaN")


def test_a_fresh_joint_state_gives_a_safe_trajectory_clamped_into_the_limits(rig, tally):
    group, driver = rig
    keep_joints(driver, JOINTS, [1.0, -1.0])
    far = (JOINTS, [0.0, 0.3, 0.6], np.array([[1.0, -1.0], [15.0, -14.0], [25.0, -30.0]]))  # beyond limits, fast
    stamp = send_answered(driver, far)
    names, times, positions, velocities = answered(driver, stamp)[0].trajectory()
    assert names == JOINTS
    assert safety_problems(names, times, positions, velocities, np.array([1.0, -1.0]), SafetyConfig(LIMITS)) == []
    assert positions.max() <= 10.0 and positions.min() >= -10.0 and np.abs(velocities).max() <= 5.0 + 1e-6
    tally.bad_input("robot: path beyond the position and speed limits (clamped)")


def test_an_arm_and_a_gripper_publishing_apart_on_joint_states_make_one_robot(rig, tally):
    """The newest message was the robot's state: with a gripper's driver speaking last, the arm's
    joints were missing and no trajectory was made."""
    group, driver = rig
    keep_joints(driver, JOINTS, [1.0, -1.0], rate=20.0)  # as the tests around it leave the robot
    stop = threading.Event()

    def gripper() -> None:
        while not stop.wait(0.002):
            driver.joints(["gripper"], [0.02])

    thread = threading.Thread(target=gripper, daemon=True)
    thread.start()
    try:
        before = values(driver)
        for _ in range(5):  # one after the other: a path sent before the last is answered supersedes it
            stamp = driver.path(*PATH)
            if not until(lambda s=stamp: answered(driver, s), 10):
                raise AssertionError(f"no trajectory for a path: {values(driver)['last_problem']}")
        after = values(driver)
    finally:
        stop.set()
        thread.join()
    missing = "no_start_joints_missing"
    assert int(after.get(missing, 0)) == int(before.get(missing, 0)), after
    tally.bad_input("robot: an arm and a gripper publishing apart on joint_states")


def test_an_unreadable_joint_state_is_counted_and_the_one_before_kept(rig, tally):
    """A JointState naming a joint twice or with fewer positions than names was refused with a
    warning but counted nowhere on /diagnostics."""
    group, driver = rig
    keep_joints(driver, JOINTS, [1.0, -1.0], rate=20.0)
    before = values(driver)
    sent = driver.now_ns()
    driver.joints(["joint_1", "joint_1"], [0.0, 2.0])
    driver.joints(JOINTS, [0.0])
    rejected = int(before["joint_states_rejected"])
    after = driver.wait_for_status(
        "hdb_synthesiser", lambda v: int(v["joint_states_rejected"]) >= rejected + 2, sent, 10, "2 rejected"
    )[1]
    assert int(after["joint_states_rejected"]) == rejected + 2, after
    assert "a joint_states message not used" in after["last_problem"], after["last_problem"]
    stamp = send_answered(driver)  # from the robot's joints as they were
    assert np.allclose(answered(driver, stamp)[0].trajectory()[2][0], [1.0, -1.0], atol=0.05)
    tally.bad_input("robot: unreadable joint_states (counted, the one before kept)")


def test_a_malformed_path_is_refused(rig, tally):
    group, driver = rig
    before = int(values(driver)["malformed_paths"])
    stamp = driver.path(JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [np.nan, 1.0]]))
    after = counted(driver, "malformed_paths", before, stamp)
    assert int(after["malformed_paths"]) == before + 1 and not answered(driver, stamp), after
    send_answered(driver, (JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [1.0, 1.0]])))  # and the next is answered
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
    keep_joints(driver, JOINTS, [0.0, 0.0])
    before = values(driver)
    stamp = driver.path(*path)
    after = counted(driver, "malformed_paths", int(before["malformed_paths"]), stamp)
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
    stamp = driver.path(JOINTS, [0.0, 1.0], np.array([[1.0, -1.0], [12.0, -1.0]]))
    after = counted(driver, "refused_unsafe", before, stamp)
    assert int(after["refused_unsafe"]) == before + 1 and not answered(driver, stamp), after
    assert "joint_1 position" in after["last_problem"] and "outside [-10, 10]" in after["last_problem"]
    (result,) = driver.set_parameters("hdb_synthesiser", {"limit_mode": "clamp"})
    assert result.successful
    tally.bad_input("robot: path beyond the limits (refused in refuse mode)")


def test_a_start_outside_the_limits_would_jump_and_is_refused(rig, tally):
    group, driver = rig
    keep_joints(driver, JOINTS, [12.0, 0.0])  # the robot is beyond position_max: clipping would jump 2
    before = int(values(driver)["refused_unsafe"])
    stamp = driver.path(JOINTS, [0.0, 1.0], np.array([[12.0, 0.0], [5.0, 0.0]]))
    after = counted(driver, "refused_unsafe", before, stamp)
    assert int(after["refused_unsafe"]) == before + 1 and not answered(driver, stamp), after
    assert "joint_1 first point 10 jumps 2 from the current 12" in after["last_problem"], after["last_problem"]
    tally.bad_input("robot: first point would jump from the current joints")


def test_a_joint_state_beyond_any_joints_no_trajectory(rig, tally):
    """A velocity of 1e160 is finite: squared in time scaling it raised OverflowError (worker_failures 1)."""
    group, driver = rig
    keep_joints(driver, JOINTS, [0.0, 0.0], velocities=[1e160, 0.0])
    refused_for(driver, "unsafe", "joint_1 velocity 1e+160 is beyond ±1e+09")
    assert values(driver)["worker_failures"] == "0"
    tally.bad_input("robot: joint_states velocity beyond any joint's")


def test_a_joint_velocity_over_its_limit_is_clipped_or_refused(rig, tally):
    """Moved on at a 50 rad/s spike (limit 5) for 0.1 s, the first point was 5 rad from the joints."""
    group, driver = rig
    before = int(values(driver).get("start_velocities_clipped", 0))
    keep_joints(driver, JOINTS, [0.0, 0.0], velocities=[50.0, 0.0], lag_ns=NS // 10)
    stamp = send_answered(driver, (JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [0.1, 0.0]])))
    positions = answered(driver, stamp)[0].trajectory()[2]
    assert np.abs(positions[0]).max() <= 0.1 + 5.0 * 0.1 + 1e-9, positions[0]  # max_start_step + 5 rad/s for 0.1 s
    after = values(driver)
    assert int(after["start_velocities_clipped"]) == before + 1, after
    assert "joint_1 velocity 50 over its limit 5: clipped" in after["last_problem"], after["last_problem"]
    (result,) = driver.set_parameters("hdb_synthesiser", {"limit_mode": "refuse"})
    assert result.successful, result.reason
    keep_joints(driver, JOINTS, [0.0, 0.0], velocities=[50.0, 0.0])
    refused_for(driver, "unsafe", "joint_1 velocity 50 over its limit 5 (limit_mode refuse)")
    (result,) = driver.set_parameters("hdb_synthesiser", {"limit_mode": "clamp"})
    assert result.successful, result.reason
    tally.bad_input("robot: joint_states velocity over its limit (clipped; refused in refuse mode)")


def test_min_publish_period_set_back_applies_at_once(rig):
    """Set to 600 s and back to 0, no trajectory came for the 600 s: the worker slept out the old period."""
    group, driver = rig
    keep_joints(driver, JOINTS, [0.0, 0.0])
    small = (JOINTS, [0.0, 0.5], np.array([[0.0, 0.0], [0.3, 0.3]]))
    send_answered(driver, small)
    (result,) = driver.set_parameters("hdb_synthesiser", {"min_publish_period": 600.0})
    assert result.successful, result.reason
    before = values(driver)
    stamp = driver.path(*small)
    counted(driver, "paths_received", int(before["paths_received"]), stamp)  # it has the path
    after = values(driver)  # and a diagnostics period later, still no trajectory: within 600 s of the last one
    assert after["trajectories_published"] == before["trajectories_published"] and not answered(driver, stamp), after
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
