"""From a received robot path to the trajectory sent: what is refused as malformed, and planning."""

import numpy as np
import pytest

from hdb_collab.core.synthesis import synthesise
from hdb_collab.core.trajectory import TimedPath, Trajectory
from hdb_collab.live.controller import JointLimits, implied_speed, limit_trajectory
from hdb_collab.live.follower import TrajectoryFollower
from hdb_collab.live.planning import (
    SETTLE,
    PathError,
    PlanningError,
    approach,
    approach_duration,
    approach_speed,
    plan_from,
    plan_trajectory,
    robot_path,
    still_ahead,
)
from hdb_collab.live.safety import SafetyConfig, make_safe

JOINTS = ["joint_1", "joint_2"]


def test_a_received_path_runs_from_its_first_point_due_at_its_time_from_start():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    path, delay = robot_path(JOINTS, np.array([0.5, 1.0, 2.5]), points, 60.0)
    assert path.times.tolist() == [0.0, 0.5, 2.0] and path.duration == 2.0 and delay == 0.5
    path, delay = robot_path(JOINTS, np.array([0.0, 1.0, 2.5]), points, 60.0)
    assert path.times.tolist() == [0.0, 1.0, 2.5] and path.duration == 2.5 and delay == 0.0


@pytest.mark.parametrize(
    ("names", "times", "reason"),
    [
        ([], [0.0, 1.0], "the path has no joint names"),
        (["joint_1", "joint_1"], [0.0, 1.0], r"joint names repeat 'joint_1': \['joint_1', 'joint_1'\]"),
        (JOINTS, [0.0, 1e5], "ends 100000 s after its stamp, later than max_path_duration 60 s$"),
        (
            JOINTS,
            [59.0, 61.0],
            r"ends 61 s after its stamp, later than max_path_duration 60 s \(its first point is due 59 s",
        ),
        (JOINTS, [-0.5, 1.0], r"negative time_from_start \(-0.5 s\): due before its stamp"),
    ],
)
def test_a_path_without_distinct_joints_too_long_or_due_before_its_stamp_is_malformed(names, times, reason):
    """The trajectory lasts from the stamp to the path's end: that is what ``max_path_duration`` bounds."""
    with pytest.raises(PathError, match=reason):
        robot_path(names, np.array(times), np.zeros((2, len(names))), 60.0)
    assert robot_path(JOINTS, np.array([0.0, 60.0]), np.zeros((2, 2)), 60.0)[0].duration == 60.0
    assert robot_path(JOINTS, np.array([30.0, 60.0]), np.zeros((2, 2)), 60.0)[0].duration == 30.0


def test_a_path_point_beyond_any_joints_is_malformed():
    """1e200 is finite, but planning overflowed on it (time scaling squared 1e200 / 5 rad/s)."""
    points = np.array([[0.0, 0.0], [1e200, 0.0]])
    with pytest.raises(PathError, match=r"the path's joint_1 position 1e\+200 at point 1 is beyond ±1e\+09"):
        robot_path(JOINTS, np.array([0.0, 1.0]), points, 60.0)
    points[1, 0] = -1e9
    assert robot_path(JOINTS, np.array([0.0, 1.0]), points, 60.0)[0].goal.tolist() == [-1e9, 0.0]


PATH = TimedPath(np.array([0.0, 1.0, 2.0]), np.array([[0.0, 0.0], [0.5, 0.2], [1.0, 0.4]]), 2.0)
SLOW = SafetyConfig(JointLimits(("*",), (-np.inf,), (np.inf,), (0.5,)))


def test_the_part_of_a_path_still_ahead_starts_where_the_path_is_then():
    ahead = still_ahead(PATH, 0.5)
    assert ahead.times.tolist() == [0.0, 0.5, 1.5] and ahead.duration == 1.5
    assert np.allclose(ahead.points, [[0.25, 0.1], [0.5, 0.2], [1.0, 0.4]])
    over = still_ahead(PATH, 3.0)
    assert over.times.tolist() == [0.0] and over.points.tolist() == [[1.0, 0.4]] and over.duration == 0.0
    assert still_ahead(PATH, 0.0) is PATH and still_ahead(PATH, -0.1) is PATH


def reference_plan(path: TimedPath, elapsed: float, current: np.ndarray, hold: float) -> Trajectory:
    """``plan_from`` for a first point due at 0 as of 1facb34 (before first points due later),
    written out: the DMP from the joints along the path sampled at ``elapsed`` and the via points
    after it, on the stamp's clock, held at the goal until ``elapsed + hold``."""
    later = path.times > elapsed
    if elapsed > 0:
        points = np.vstack([[np.interp(elapsed, path.times, column) for column in path.points.T], path.points[later]])
        path = TimedPath(np.concatenate([[0.0], path.times[later] - elapsed]), points, max(path.duration - elapsed, 0))
    planned = synthesise(path, current, 0.05)
    times, positions = planned.times + elapsed, planned.positions
    if times[-1] < elapsed + hold:
        times, positions = np.append(times, elapsed + hold), np.vstack([positions, positions[-1]])
    return Trajectory(times, positions, np.zeros_like(positions), np.zeros_like(positions))


@pytest.mark.parametrize("elapsed", [0.0, 0.05, 0.7, 1.5, 3.0])
def test_a_path_whose_first_point_is_due_at_0_is_planned_as_before(elapsed):
    """``delay`` 0 (what the recogniser sends): bit for bit the plan of 1facb34 (``make demo``'s
    figures depend on it)."""
    current = np.array([0.1, 0.0])
    trajectory = plan_from(PATH, elapsed, JOINTS, current, None, 0.05, hold=0.2, delay=0.0)
    before = reference_plan(PATH, elapsed, current, 0.2)
    assert np.array_equal(trajectory.times, before.times)
    assert np.array_equal(trajectory.positions, before.positions)


ZIGZAG = TimedPath(
    np.array([0.0, 0.4, 0.8, 1.2, 1.6, 2.0]),
    np.array([[0.0, 0.0], [0.3, 0.1], [0.0, 0.2], [0.3, 0.3], [0.0, 0.4], [0.3, 0.5]]),
    2.0,
)


@pytest.mark.parametrize("delay", [1.0, 10.0, 30.0])
def test_the_robot_waits_at_a_first_point_due_long_after_the_stamp_and_then_follows_the_paths_shape(delay):
    """One DMP over the wait and the path left the first point 0.75 s early at 10 s (1.9 s at 30 s)
    and cut the zigzag to 0.244 (0.227) of its 0.3: the wait is its own segment, the path planned as
    one due at 0."""
    path, due = robot_path(JOINTS, ZIGZAG.times + delay, ZIGZAG.points, 60.0)
    current = ZIGZAG.points[0].copy()
    trajectory = plan_from(path, 0.0, JOINTS, current, None, 0.05, hold=0.2, delay=due)
    waiting = trajectory.times < delay
    assert np.abs(trajectory.positions[waiting] - current).max() <= 0.01
    planned = plan_from(ZIGZAG, 0.0, JOINTS, current, None, 0.05, hold=0.2)  # the same path due at 0
    after = trajectory.times >= delay
    np.testing.assert_allclose(trajectory.times[after], planned.times + delay, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trajectory.positions[after], planned.positions, rtol=0, atol=1e-12)
    assert np.ptp(trajectory.positions[after, 0]) == pytest.approx(0.3, abs=0.005)
    robot, stamp = TrajectoryFollower(JOINTS, current), 100.0
    robot.accept(JOINTS, trajectory.times, trajectory.positions, trajectory.velocities, stamp=stamp, now=stamp)
    assert np.abs(robot.state(stamp + delay - 0.01)[0] - current).max() <= 0.01
    for t, point in zip(ZIGZAG.times, ZIGZAG.points, strict=True):
        assert np.allclose(robot.state(stamp + delay + t)[0], point, atol=0.05), t


@pytest.mark.parametrize("delay", [10.0, 30.0])
def test_a_robot_drifting_slowly_at_the_first_point_is_stopped_there_for_a_long_wait(delay):
    """Its velocity (joint-state noise, say) is brought to rest within ``SETTLE`` s: carried over the
    whole wait it would take the robot 0.16 * velocity * wait off the point (0.1 rad at 30 s)."""
    path, due = robot_path(JOINTS, ZIGZAG.times + delay, ZIGZAG.points, 60.0)
    drift = np.array([0.02, -0.02])
    trajectory = plan_from(path, 0.0, JOINTS, ZIGZAG.points[0], drift, 0.05, hold=0.2, delay=due)
    assert np.array_equal(trajectory.velocities[0], drift)
    waiting = trajectory.times < delay
    assert np.abs(trajectory.positions[waiting] - ZIGZAG.points[0]).max() <= 0.01
    assert np.all(trajectory.velocities[waiting & (trajectory.times >= SETTLE)] == 0)


@pytest.mark.parametrize("velocity", [None, np.array([0.3, -0.2])])
def test_the_approach_goes_from_the_joints_and_their_velocity_to_the_first_point_without_a_jolt(velocity):
    current = np.array([0.4, -0.2])
    trajectory = plan_from(PATH, 0.25, JOINTS, current, velocity, 0.05, hold=0.2, delay=1.0)
    start = np.zeros(2) if velocity is None else velocity
    assert trajectory.times[0] == 0.25 and np.all(np.diff(trajectory.times) > 0)
    assert np.array_equal(trajectory.positions[0], current) and np.array_equal(trajectory.velocities[0], start)
    junction = int(np.flatnonzero(trajectory.times == 1.0)[0])  # the first point, due at 1 s
    assert np.array_equal(trajectory.positions[junction], PATH.points[0])
    assert np.array_equal(trajectory.velocities[junction], np.zeros(2))
    # Positions and velocities change across the junction no more than between any other samples;
    # the acceleration steps to the path's first, as a path due at 0 starts from rest.
    steps = [np.abs(np.diff(field, axis=0)).max(axis=1) for field in (trajectory.positions, trajectory.velocities)]
    for step in steps:
        assert step[junction - 1] <= step.max() and step[junction - 1] < 0.5 * step[: junction - 1].max() + 1e-12
    from_rest = plan_trajectory(PATH, JOINTS, PATH.points[0], None, 0.05)
    assert np.array_equal(trajectory.accelerations[junction], from_rest.accelerations[0])


def test_the_approach_from_rest_peaks_at_1_875_times_its_mean_speed():
    distance, nothing = np.array([0.6, -0.3]), np.zeros(2)
    assert approach_speed(distance, nothing, 2.0) == pytest.approx(1.875 * np.abs(distance) / 2.0)
    assert approach_duration(distance, nothing, 0.3, np.array([0.45, np.inf])) == pytest.approx(2.5)
    assert approach_duration(distance, nothing, 3.0, np.array([0.45, np.inf])) == 3.0  # the lead allows it
    moving = np.array([0.2, 0.0])  # already moving towards it: the formula's time is not enough
    duration = approach_duration(distance, moving, 0.3, np.array([0.45, np.inf]))
    assert approach_speed(distance, moving, duration)[0] <= 0.45
    samples = approach(nothing, nothing, distance, 2.0, 0.01)
    assert np.abs(samples.velocities).max(axis=0) == pytest.approx(1.875 * np.abs(distance) / 2.0)


LIMITED = JointLimits(("*",), (-np.inf,), (np.inf,), (0.45,))
STEADY = TimedPath(np.arange(6) * 2.0, np.column_stack([np.linspace(0.6, 1.2, 6), np.zeros(6)]), 10.0)  # 0.06 rad/s


def test_under_a_speed_limit_only_the_approach_is_late():
    """0.6 rad due in 0.3 s at 0.45 rad/s: time scaling the whole trajectory made every point late
    (the last 2.9 s); the approach alone takes the 2.5 s a minimum-jerk move needs, the path follows
    from there at its own pace."""
    safety = SafetyConfig(LIMITED, "clamp")
    path, due = robot_path(JOINTS, STEADY.times + 0.3, STEADY.points, 60.0)
    trajectory = plan_from(path, 0.0, JOINTS, np.zeros(2), None, 0.05, hold=0.2, delay=due, safety=safety)
    safe = make_safe(trajectory, JOINTS, np.zeros(2), safety)
    assert np.array_equal(safe.times, trajectory.times)  # nothing left to slow down
    assert np.abs(trajectory.velocities).max() <= 0.45 * (1 + 1e-6)
    assert implied_speed(trajectory.times, trajectory.positions).max() <= 0.45 * (1 + 1e-6)
    planned = plan_trajectory(STEADY, JOINTS, STEADY.points[0], None, 0.05)
    after = trajectory.times >= 2.5
    np.testing.assert_allclose(trajectory.times[after], planned.times + 2.5, rtol=0, atol=1e-9)
    np.testing.assert_allclose(trajectory.positions[after], planned.positions, rtol=0, atol=1e-12)
    # A path over the limit itself is slowed on its own: the approach is not.
    fast = SafetyConfig(JointLimits(("*",), (-np.inf,), (np.inf,), (0.05,)), "clamp")
    slowed = plan_from(path, 0.0, JOINTS, np.zeros(2), None, 0.05, hold=0.2, delay=due, safety=fast)
    arrival = 1.875 * 0.6 / 0.05
    assert np.array_equal(slowed.positions[slowed.times == arrival], STEADY.points[:1])
    assert make_safe(slowed, JOINTS, np.zeros(2), fast).times[-1] == pytest.approx(slowed.times[-1])


def test_a_start_velocity_a_hair_over_its_limit_is_approached_as_one_at_it():
    """``start_state`` lets -1.0000005 rad/s through a 1 rad/s limit (rounding): its approach was not
    lengthened and ran at 1.45 rad/s, so clamp slowed the whole trajectory (the first point 0.87 s
    on, not 0.93) and refuse refused it as too fast where the one at the limit was refused as due
    too soon. Now both are planned alike."""
    path, due = robot_path(["joint_1"], np.array([0.6, 1.6]), np.array([[0.3], [0.3]]), 60.0)
    limits = JointLimits(("*",), (-np.inf,), (np.inf,), (1.0,))
    clamp, refuse = (
        SafetyConfig(limits, "clamp", max_start_step=1.0),
        SafetyConfig(limits, "refuse", max_start_step=1.0),
    )
    sent, refusals = [], []
    for velocity in (np.array([-1.0]), np.array([-1.0 - 5e-7])):
        trajectory = plan_from(path, 0.0, ["joint_1"], np.zeros(1), velocity, 0.05, delay=due, safety=clamp)
        safe = make_safe(trajectory, ["joint_1"], np.zeros(1), clamp)
        np.testing.assert_allclose(safe.times, trajectory.times, rtol=1e-6)  # within the limit as planned: not slowed
        sent.append(safe)
        with pytest.raises(PlanningError, match="the approach to the first point is too fast") as raised:
            plan_from(path, 0.0, ["joint_1"], np.zeros(1), velocity, 0.05, delay=due, safety=refuse)
        refusals.append(str(raised.value))
    np.testing.assert_allclose(sent[0].times, sent[1].times, rtol=1e-6)
    arrival = sent[0].times[np.flatnonzero(np.isclose(sent[0].positions[:, 0], 0.3, atol=1e-9))[0]]
    assert arrival == pytest.approx(0.9308, abs=1e-4) and refusals[0] == refusals[1]


@pytest.mark.parametrize("limit", [1e-5, 1e-160])
def test_an_approach_the_speed_limits_stretch_beyond_a_trajectorys_points_is_refused(limit):
    """0.6 rad at 1e-5 rad/s took 112 500 s: 2.25 million points planned for 8 s; at 1e-160 numpy
    could not allocate them and the error escaped the node's handling."""
    path, due = robot_path(JOINTS, STEADY.times + 0.3, STEADY.points, 60.0)
    crawling = SafetyConfig(JointLimits(("*",), (-np.inf,), (np.inf,), (limit,)), "clamp")
    with pytest.raises(PlanningError, match=r"the approach to the first point would take .* more than 100000"):
        plan_from(path, 0.0, JOINTS, np.zeros(2), None, 0.05, delay=due, safety=crawling)


def test_in_refuse_mode_an_approach_too_fast_for_the_limits_is_refused_and_named():
    path, due = robot_path(JOINTS, STEADY.times + 0.3, STEADY.points, 60.0)
    refuse = SafetyConfig(LIMITED, "refuse")
    with pytest.raises(
        PlanningError, match=r"the approach to the first point is too fast: joint_1 moves 0.6 in the 0.3"
    ):
        plan_from(path, 0.0, JOINTS, np.zeros(2), None, 0.05, delay=due, safety=refuse)
    # With time enough, refuse mode lets the approach through as planned.
    path, due = robot_path(JOINTS, STEADY.times + 3.0, STEADY.points, 60.0)
    trajectory = plan_from(path, 0.0, JOINTS, np.zeros(2), None, 0.05, delay=due, safety=refuse)
    assert trajectory.times[np.flatnonzero(np.all(trajectory.positions == STEADY.points[0], axis=1))[0]] == 3.0
    assert make_safe(trajectory, JOINTS, np.zeros(2), refuse) is trajectory


@pytest.mark.parametrize(("elapsed", "delay"), [(0.0, 1.0), (0.05, 1.0), (0.5, 1.0), (1.5, 1.0), (0.0, 0.3)])
def test_a_first_point_due_later_is_reached_at_the_stamp_plus_its_time_from_start(elapsed, delay):
    """As joint_trajectory_controller runs it: from the joints on receipt to the first point by
    ``delay``, then each via point at ``delay`` plus its time; a late path from where the robot is.
    The joints are 0.1 behind where the path is (its first point until that is due), in line with it:
    no corner for the DMP to round."""
    current = PATH.sample(np.array([max(elapsed - delay, 0.0)]))[0] - [0.1, 0.04]
    trajectory = make_safe(
        plan_from(PATH, elapsed, JOINTS, current, None, 0.05, hold=0.2, delay=delay), JOINTS, current, SafetyConfig()
    )
    assert trajectory.times[0] == elapsed and np.array_equal(trajectory.positions[0], current)
    assert trajectory.times[-1] >= max(delay + PATH.duration, elapsed + 0.2)
    robot, stamp = TrajectoryFollower(JOINTS, current), 100.0
    times, positions, velocities = trajectory.times, trajectory.positions, trajectory.velocities
    robot.accept(JOINTS, times, positions, velocities, stamp=stamp, now=stamp + elapsed)

    def at(t: float) -> np.ndarray:
        return robot.state(stamp + t)[0]

    if delay > elapsed:  # on its way to the first point, not there before it is due
        halfway = (elapsed + delay) / 2
        assert np.allclose(at(halfway), (current + PATH.points[0]) / 2, atol=0.03), at(halfway)
        assert np.allclose(at(delay), PATH.points[0], atol=0.03), at(delay)
    for t, point in zip(PATH.times, PATH.points, strict=True):
        if delay + t > elapsed + 0.3:  # a late start catches up with the path within 0.3 s
            assert np.allclose(at(delay + t), point, atol=0.03), (t, at(delay + t))
    assert np.allclose(at(delay + PATH.duration + 0.1), PATH.goal)


def test_time_scaling_keeps_the_start_of_a_trajectory_that_starts_later():
    late = plan_from(PATH, 0.7, JOINTS, np.zeros(2), None, 0.05)
    slowed = limit_trajectory(late, JOINTS, SLOW.limits)
    assert slowed.times[0] == late.times[0] == 0.7 and slowed.duration > late.duration
    assert implied_speed(slowed.times, slowed.positions).max() <= 0.5 * (1 + 1e-6)


@pytest.mark.parametrize("elapsed", [0.0, 0.05, 0.5, 1.9, 3.0])
def test_a_path_answered_late_is_run_as_it_was_checked_from_where_the_robot_is(elapsed):
    """A controller reads time_from_start from the path's stamp: what it runs from the moment it
    takes the trajectory (``elapsed`` s after the stamp) starts at the joints and keeps the limits."""
    current = np.array([0.1, 0.0])
    trajectory = make_safe(plan_from(PATH, elapsed, JOINTS, current, None, 0.05, hold=0.2), JOINTS, current, SLOW)
    assert trajectory.times[0] == elapsed and np.array_equal(trajectory.positions[0], current)
    assert trajectory.times[-1] >= elapsed + 0.2 and np.allclose(trajectory.positions[-1], PATH.goal)
    robot, stamp = TrajectoryFollower(JOINTS, current), 100.0
    times, positions, velocities = trajectory.times, trajectory.positions, trajectory.velocities
    robot.accept(JOINTS, times, positions, velocities, stamp=stamp, now=stamp + elapsed)
    clock = stamp + elapsed + np.arange(0.0, trajectory.duration - elapsed + 0.1, 0.005)
    run = np.array([robot.state(t)[0] for t in clock])
    assert np.allclose(run[0], current)
    assert np.abs(np.diff(run, axis=0)).max() <= 0.5 * 0.005 * (1 + 1e-6)
    assert np.allclose(run[-1], PATH.goal)


@pytest.mark.parametrize("lead", [1e-9, 0.06, 0.3])
def test_a_first_point_due_soon_is_approached_as_smoothly_as_one_due_at_once(lead):
    """Without speed limits a separate approach would cover 0.5 rad in one period when the first point
    is due 1e-9 s ahead (declared 0 at both ends, implied 10 rad/s); one DMP through the path is as
    smooth as for a first point due at once."""
    current = PATH.points[0] - [0.5, 0.2]
    at_once = plan_from(PATH, 0.0, JOINTS, current, None, 0.05, hold=0.2)
    soon = plan_from(PATH, 0.0, JOINTS, current, None, 0.05, hold=0.2, delay=lead)
    assert np.array_equal(soon.positions[0], current)
    for trajectory in (at_once, soon):
        assert implied_speed(trajectory.times, trajectory.positions).max() < 2.5
        assert np.abs(trajectory.velocities).max() < 2.5
    assert (
        implied_speed(soon.times, soon.positions).max() <= 1.5 * implied_speed(at_once.times, at_once.positions).max()
    )


def test_a_refusal_names_the_joint_whose_own_move_needs_the_longest():
    """Joint b has the larger distance for its limit, but joint a, moving away from its first point,
    is the one that cannot reach it in time (found among 3000 random cases; the distance ratio
    named b)."""
    lead, distance = 0.6866058786407934, np.array([0.28573893263545824, 0.5973088750622644])
    velocity = np.array([-0.5765885919174865, 0.10321361308359256])
    limits = SafetyConfig(
        JointLimits(("a", "b"), (-np.inf,) * 2, (np.inf,) * 2, (1.0123046400937448, 1.6826449511661854)), "refuse"
    )
    path = TimedPath(np.array([0.0, 0.5]), np.vstack([distance, distance]), 0.5)
    with pytest.raises(PlanningError, match=r"too fast: a moves 0\.285739 in the 0\.686606 s"):
        plan_from(path, 0.0, ["a", "b"], np.zeros(2), velocity, 0.05, delay=lead, safety=limits)
