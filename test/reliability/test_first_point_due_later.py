"""Paths whose first point is due after their stamp, through a real hdb_synthesiser and hdb_sim_robot.

Each point of a path is to be reached at the stamp plus its ``time_from_start``; before a first point
due later the robot goes from where it is to that point, as joint_trajectory_controller does. The
driver plays a user's planner (our recogniser always sends 0); the sim robot's ``joint_states``
show what the robot did, read at the path's stamp plus the points' times.
"""

from __future__ import annotations

import numpy as np
import pytest

from hdb_collab.live.accounting import synthesiser_counts
from hdb_collab.live.conversions import NS
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain, use_discovery_profile
from test.nodes.conftest import log_count, wait_for_log
from test.reliability.driver import Driver
from test.reliability.test_path_age import JOINTS, at, robot_states, synthesising
from test.reliability.test_robot import answered

# The driver announces itself as often as the nodes do (before any test of this module makes a context).
use_discovery_profile()
NEAR = 0.03  # rad: the DMP's rounding of a corner, and one joint-state period of motion (10 ms)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    logs = tmp_path_factory.mktemp("first_point_due_later")
    with ros_domain() as domain, ProcessGroup(domain, logs) as group, Driver(domain) as driver:
        group.start("hdb_sim_robot", node_command("sim_robot"))
        group.start("hdb_synthesiser", node_command("synthesiser", "--ros-args", "-p", "diagnostics_period:=0.2"))
        wait_for_log(group, "hdb_synthesiser", "ready: limits")
        driver.wait_for_subscribers(driver.path_pub)
        node = driver.node
        driver.wait_for(lambda: node.count_subscribers("/joint_trajectory") >= 2, what="the robot's subscription")
        driver.wait_for(lambda: node.count_subscribers("/joint_states") >= 2, what="the synthesiser's joint_states")
        driver.wait_for(lambda: driver.count("/joint_states") > 0, what="the robot's joint_states")
        driver.wait_for(lambda: synthesising(driver), what="the synthesiser reading the robot's joint_states")
        yield group, driver


def run_path(driver: Driver, times: list[float], points: np.ndarray, late: float = 0.0):
    """Send a path stamped ``late`` s ago, wait until the robot is at its goal; returns the robot's
    joints as a function of seconds after the stamp."""
    before = driver.now_ns()
    stamp = driver.path(JOINTS, times, points, stamp_ns=driver.now_ns() - round(late * NS))
    driver.wait_for(lambda: answered(driver, stamp), 10, "a trajectory")
    driver.wait_for(lambda: at(driver, points[-1]), 15, "the robot at the goal")
    stamps, positions = robot_states(driver, before)
    seconds = stamps - stamp / NS
    return lambda t: np.array([np.interp(t, seconds, column) for column in positions.T])


def test_a_first_point_due_later_is_reached_then_not_at_the_stamp(rig):
    group, driver = rig
    driver.wait_for(lambda: at(driver, np.zeros(2)), 10, "the robot at rest at its start")
    points = np.array([[0.0, 0.0], [0.5, 0.2], [1.0, 0.4]])
    robot = run_path(driver, [1.0, 2.0, 3.0], points)
    # Run from the stamp, the robot left at once and was at the second point at 1.0 s.
    assert np.allclose(robot(0.5), points[0], atol=NEAR), robot(0.5)
    assert np.allclose(robot(1.0), points[0], atol=NEAR), robot(1.0)
    assert np.allclose(robot(2.0), points[1], atol=NEAR), robot(2.0)


def test_before_a_first_point_due_later_the_robot_goes_from_where_it_is_to_it(rig):
    group, driver = rig
    start = np.array([1.0, 0.4])  # the goal of the path before
    points = np.array([[0.6, 0.2], [0.2, 0.0]])
    robot = run_path(driver, [1.0, 2.0], points)
    assert np.allclose(robot(0.0), start, atol=NEAR), robot(0.0)
    assert np.allclose(robot(0.5), (start + points[0]) / 2, atol=NEAR), robot(0.5)  # on its way, not there
    assert np.allclose(robot(1.0), points[0], atol=NEAR), robot(1.0)
    assert np.allclose(robot(2.0), points[1], atol=NEAR), robot(2.0)


def test_a_late_path_whose_first_point_is_still_to_come_is_run_on_its_stamps_clock(rig):
    """Stamped 0.5 s ago (later than max_extrapolation: planned from now), first point due at 1.0 s:
    the robot waits at it until then, where one run from the first point was 0.5 s into the path."""
    group, driver = rig
    points = np.array([[0.2, 0.0], [0.7, 0.2]])  # from where the robot is
    robot = run_path(driver, [1.0, 2.0], points, late=0.5)
    assert np.allclose(robot(1.0), points[0], atol=NEAR), robot(1.0)
    assert np.allclose(robot(1.5), points.mean(axis=0), atol=NEAR), robot(1.5)
    assert np.allclose(robot(2.0), points[1], atol=NEAR), robot(2.0)


def test_a_first_point_due_soon_after_a_path_a_few_ms_late_is_approached_from_where_the_robot_is(rig):
    """Stamped 0.06 s ago (within max_extrapolation), first point 0.5 rad away due at 0.09 s: planned
    from the stamp, most of the way to it was gone on arrival and the robot jumped 0.16 rad in one
    joint-state period; planned from now it moves there smoothly (0.025 rad a period at most)."""
    group, driver = rig
    start = np.array([0.7, 0.2])  # the goal of the path before
    points = np.array([[0.2, 0.0], [0.2, 0.0]])
    before = driver.now_ns()
    robot = run_path(driver, [0.09, 1.09], points, late=0.06)
    stamps, positions = robot_states(driver, before)
    assert np.allclose(positions[0], start, atol=NEAR), positions[0]
    steps = np.abs(np.diff(positions, axis=0)).max(axis=1)
    assert steps.max() < 0.1, steps.max()  # rad in one 10 ms period
    assert np.allclose(robot(1.5), points[-1], atol=NEAR), robot(1.5)


def test_the_paths_were_all_synthesised(rig):
    group, driver = rig
    assert group.stop("hdb_synthesiser") == 0
    counts = synthesiser_counts(group.log("hdb_synthesiser", 30))
    assert counts["published"] == len(driver.since("/joint_trajectory", 0)) == 4, counts
    assert log_count(group, "hdb_synthesiser", r"no speed limit for \* ") == 1  # the defaults: said once, at start
