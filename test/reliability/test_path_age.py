"""Paths answered late, through a real hdb_synthesiser and hdb_sim_robot: the robot runs what was checked.

A controller reads ``time_from_start`` from the trajectory's stamp (the path's). The driver plays the
recogniser, sending paths stamped in the past; the sim robot's ``joint_states`` show what the robot did.
"""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from hdb_collab.live.accounting import synthesiser_counts
from hdb_collab.live.conversions import NS
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from test.nodes.conftest import wait_for_log
from test.reliability.driver import Driver
from test.reliability.test_robot import answered, counted, values

JOINTS = ["joint_1", "joint_2"]
SPEED = 0.5  # rad/s, every joint
PARAMETERS = ["-p", f"max_velocity:=[{SPEED}]", "-p", "diagnostics_period:=0.2"]
OUT = ([0.0, 1.0, 2.0], np.array([[0.0, 0.0], [0.5, 0.2], [1.0, 0.4]]))
BACK = ([0.0, 1.0, 2.0], np.array([[1.0, 0.4], [0.5, 0.2], [0.0, 0.0]]))


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    logs = tmp_path_factory.mktemp("path_age")
    with ros_domain() as domain, ProcessGroup(domain, logs) as group, Driver(domain) as driver:
        group.start("hdb_sim_robot", node_command("sim_robot"))
        group.start("hdb_synthesiser", node_command("synthesiser", "--ros-args", *PARAMETERS))
        wait_for_log(group, "hdb_synthesiser", "ready: limits")
        driver.wait_for_subscribers(driver.path_pub)
        node = driver.node
        driver.wait_for(lambda: node.count_publishers("/joint_trajectory") >= 1, what="the synthesiser's trajectories")
        driver.wait_for(lambda: node.count_subscribers("/joint_trajectory") >= 2, what="the robot's subscription")
        driver.wait_for(lambda: node.count_subscribers("/joint_states") >= 2, what="the synthesiser's joint_states")
        driver.wait_for(lambda: driver.count("/joint_states") > 0, what="the robot's joint_states")
        driver.wait_for(lambda: synthesising(driver), what="the synthesiser reading the robot's joint_states")
        yield group, driver


def synthesising(driver: Driver) -> bool:
    """The synthesiser's diagnostics say it has fresh joint states (the graph says only that it subscribed)."""
    status = driver.status("hdb_synthesiser")
    return status is not None and status.message == "synthesising"


def robot_states(driver: Driver, since_ns: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (s) and positions ``(N, 2)`` of the robot's joint_states received after ``since_ns``."""
    states = [deserialize_message(r.data, JointState) for r in driver.since("/joint_states", since_ns)]
    stamps = np.array([s.header.stamp.sec + s.header.stamp.nanosec / NS for s in states])
    return stamps, np.array([[s.position[s.name.index(j)] for j in JOINTS] for s in states])


def at(driver: Driver, goal: np.ndarray) -> bool:
    """Whether the robot's newest joint state is at ``goal``."""
    with driver.lock:
        newest = driver.received["/joint_states"][-1]
    state = deserialize_message(newest.data, JointState)
    return np.allclose([state.position[state.name.index(j)] for j in JOINTS], goal, atol=1e-6)


def test_a_path_answered_late_moves_the_robot_within_its_speed_limit(rig, tally):
    group, driver = rig
    driver.wait_for(lambda: at(driver, np.zeros(2)), 10, "the robot at rest at its start")
    before = driver.now_ns()
    stamp = driver.path(JOINTS, *OUT, stamp_ns=driver.now_ns() - NS // 2)  # 0.5 s late, within max_path_age
    driver.wait_for(lambda: answered(driver, stamp), 10, "a trajectory")
    driver.wait_for(lambda: at(driver, OUT[1][-1]), 15, "the robot at the goal")
    stamps, positions = robot_states(driver, before)
    # A trajectory from 0 stamped 0.5 s ago made the robot jump 0.2 rad at once (to where the motion
    # was due by then); run as sent, the robot moves no faster than its limit (slack: what the
    # first, slow segments cover between synthesis and receipt, 0.02 rad after 0.1 s).
    steps = np.abs(np.diff(positions, axis=0)) - SPEED * np.diff(stamps)[:, None]
    assert steps.max() < 0.05, (steps.max(), positions[np.argmax(steps.max(axis=1)) + 1])
    tally.bad_input("robot: path stamped 0.5 s ago (run from where the robot is)")


@pytest.mark.parametrize(("late", "says"), [(5.0, "stamped 5.0"), (-5.0, "ahead of this node's clock")])
def test_a_path_older_than_max_path_age_is_refused_and_the_robot_stays(rig, tally, late, says):
    group, driver = rig
    driver.wait_for(lambda: at(driver, OUT[1][-1]), 15, "the robot at the goal of the path before")
    before = values(driver)
    sent_at = driver.now_ns()
    stamp = driver.path(JOINTS, *BACK, driver.now_ns() - round(late * NS))
    after = counted(driver, "paths_too_old", int(before.get("paths_too_old", 0)), sent_at)
    assert int(after["paths_too_old"]) == int(before.get("paths_too_old", 0)) + 1, after
    assert says in after["last_problem"] and "max_path_age 1.0" in after["last_problem"], after["last_problem"]
    assert not answered(driver, stamp)
    _, positions = robot_states(driver, sent_at)
    assert np.allclose(positions, OUT[1][-1], atol=1e-6)  # it did not jump back to the path's start
    tally.bad_input(f"robot: path stamped {abs(late):.0f} s {'ago' if late > 0 else 'ahead'} (refused)")


def test_the_closing_line_counts_the_paths_too_old(rig):
    group, driver = rig
    assert group.stop("hdb_synthesiser") == 0
    counts = synthesiser_counts(group.log("hdb_synthesiser", 30))
    assert counts["too_old"] == 2 and counts["published"] == 1, counts
