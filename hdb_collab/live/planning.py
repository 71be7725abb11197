"""From a timed robot path to the trajectory sent to the robot: DMP synthesis, then joint limits.

A path whose first point is due ``SETTLE`` s or more after the trajectory starts, or sooner than
the speed limits can reach it, is planned in two segments: the approach, a minimum-jerk move from
the robot's joints to the first point, its velocity brought to rest within ``SETTLE`` s (a hold
when it is there at rest), then the path itself, synthesised exactly as one whose first point is
due at 0, from that point. One DMP over both would spend its basis functions on a long wait and
lose the path's shape. A first point due sooner is one DMP from the joints through the path,
shifted by the lead: an approach of its own would have to cover any distance in that lead, a jump
when it is short, where the DMP's lead-in is as smooth as for a first point due at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdb_collab.core.demonstrations import first_repeated
from hdb_collab.core.synthesis import synthesise
from hdb_collab.core.trajectory import TimedPath, Trajectory
from hdb_collab.live.controller import JointLimits, limit_trajectory
from hdb_collab.live.safety import SafetyConfig, beyond_magnitude, over_limit

# Seconds between trajectory points: joint_trajectory_controller splines between them, and rclpy
# builds a message point by point, so fewer points keep the synthesiser ahead of the stream.
DEFAULT_OUTPUT_PERIOD = 0.05


# What one trajectory may hold: planning time, memory and the message grow with it (a 1e5 s path
# at 0.05 s once took 5 s and 2.4 GB).
MAX_TRAJECTORY_POINTS = 100_000


class PlanningError(ValueError):
    """No valid trajectory could be made (the message says why)."""


class PathError(ValueError):
    """A robot path that is not one to plan from (malformed); the message says why."""


def robot_path(
    joint_names: Sequence[str], times: np.ndarray, points: np.ndarray, max_duration: float
) -> tuple[TimedPath, float]:
    """A received path ``times (P,)``, ``points (P, J)`` as a timed path from its first point, and
    when that point is due: its ``time_from_start`` (each point is reached at the stamp plus its own).

    Raises ``PathError`` without joint names, with a name repeated, with a negative
    ``time_from_start`` (a point due before the stamp), ending more than ``max_duration``
    seconds after its stamp (the planning time and the trajectory grow with that), or with a
    position beyond ``MAX_MAGNITUDE`` (no joint's: planning overflowed on 1e200); ``ValueError``
    for what ``TimedPath`` refuses (NaN, times not rising).
    """
    names = list(joint_names)
    if not names:
        raise PathError("the path has no joint names")
    if (repeated := first_repeated(names)) is not None:
        raise PathError(f"the path's joint names repeat {repeated!r}: {names}")
    times = np.asarray(times, dtype=float)
    delay = float(times[0])
    if delay < 0:
        raise PathError(f"the path's first point has a negative time_from_start ({delay:.6g} s): due before its stamp")
    end = float(times[-1])
    if end > max_duration:
        due = f" (its first point is due {delay:.6g} s after it)" if delay > 0 else ""
        raise PathError(
            f"the path ends {end:.6g} s after its stamp, later than max_path_duration {max_duration:.6g} s{due}"
        )
    path = TimedPath(times - delay, points, end - delay)
    if (problem := beyond_magnitude("position", names, path.points)) is not None:
        raise PathError(f"the path's {problem}")
    return path, delay


def plan_trajectory(
    path: TimedPath,
    joint_names: Sequence[str],
    current: np.ndarray,
    velocity: np.ndarray | None,
    period: float,
    limits: JointLimits | None = None,
) -> Trajectory:
    """The DMP trajectory from the robot's joints along ``path``, within ``limits``, every ``period``.

    Ends on the path's goal at rest; raises ``PlanningError`` if the result is not finite.
    """
    if velocity is not None and not np.all(np.isfinite(velocity)):
        velocity = None
    try:
        trajectory = synthesise(path, current, period, current_velocity=velocity)
    except ValueError as error:
        raise PlanningError(str(error)) from error
    if limits is not None:
        trajectory = limit_trajectory(trajectory, joint_names, limits)
    for field in ("times", "positions", "velocities"):
        if not np.all(np.isfinite(getattr(trajectory, field))):
            raise PlanningError(f"the synthesised trajectory has non-finite {field}")
    return trajectory


def still_ahead(path: TimedPath, elapsed: float) -> TimedPath:
    """The part of ``path`` after ``elapsed`` seconds, from 0: where the path is then, and the via
    points still to come (only the goal, held, once the path is over)."""
    if elapsed <= 0:
        return path
    later = path.times > elapsed
    times = np.concatenate([[0.0], path.times[later] - elapsed])
    points = np.vstack([path.sample(np.array([elapsed])), path.points[later]])
    return TimedPath(times, points, max(path.duration - elapsed, 0.0))


# Peak speed of a minimum-jerk move from rest to rest, per unit of distance over duration.
MIN_JERK_PEAK = 1.875
# Seconds (at most) in which the approach brings the robot's own velocity to rest: over a long lead
# that velocity would carry the robot off the point (velocity * lead * 0.16), noise included.
SETTLE = 0.5
_GRID = np.linspace(0.0, 1.0, 2001)  # where the approach's speed is checked, as a share of it


def _quintics(s: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """The quintic from rest to rest (0 to 1) and the one from unit velocity to rest (0 to 0), or
    their ``order``-th derivatives, at ``s`` in [0, 1]; each ``(len(s),)``, both 0 past 1."""
    if order == 0:
        return 10 * s**3 - 15 * s**4 + 6 * s**5, s - 6 * s**3 + 8 * s**4 - 3 * s**5
    if order == 1:
        return 30 * s**2 - 60 * s**3 + 30 * s**4, 1 - 18 * s**2 + 32 * s**3 - 15 * s**4
    return 60 * s - 180 * s**2 + 120 * s**3, -36 * s + 96 * s**2 - 60 * s**3


def _approach_at(
    times: np.ndarray, distance: np.ndarray, velocity: np.ndarray, duration: float, order: int
) -> np.ndarray:
    """The approach's change from its start (``order`` 0), velocity (1) or acceleration (2) at
    ``times`` ``(K,)`` in [0, duration], ``(K, J)``: the move over ``duration``, the start velocity
    brought to rest over ``min(duration, SETTLE)``."""
    settle = min(duration, SETTLE)
    to_point = _quintics(times / duration, order)[0]
    from_velocity = _quintics(np.minimum(times / settle, 1.0), order)[1]
    return np.outer(to_point, distance) / duration**order + np.outer(from_velocity, velocity) * settle ** (1 - order)


def approach_speed(distance: np.ndarray, velocity: np.ndarray, duration: float) -> np.ndarray:
    """The peak speed per joint ``(J,)`` of the approach moving ``distance`` ``(J,)`` from
    ``velocity`` ``(J,)`` to rest in ``duration`` s (``1.875 * distance / duration`` from rest)."""
    times = np.concatenate([_GRID * duration, _GRID * min(duration, SETTLE)])
    return np.max(np.abs(_approach_at(times, distance, velocity, duration, 1)), axis=0)


def approach_duration(distance: np.ndarray, velocity: np.ndarray, lead: float, max_velocity: np.ndarray) -> float:
    """How long the approach lasts: ``lead``, or longer when the joint speed limits ``(J,)`` do not
    allow the move in it (the shortest time they allow, when the robot is not over them already)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        needed = np.where(np.isfinite(max_velocity), MIN_JERK_PEAK * np.abs(distance) / max_velocity, 0.0)
    duration = max(lead, float(np.max(needed, initial=0.0)))
    # Within a limit as ``make_safe`` judges it (``over_limit``): a velocity a hair over its limit,
    # which ``start_state`` lets through, skipped the lengthening, and the approach ran at 1.45 x it.
    if np.any(velocity != 0) and not np.any(over_limit(np.abs(velocity), max_velocity)):
        for _ in range(60):  # from a velocity the peak is not the formula's: lengthen until within
            if not np.any(over_limit(approach_speed(distance, velocity, duration), max_velocity)):
                break
            duration *= 1.05
    return duration


def approach(
    current: np.ndarray, velocity: np.ndarray, target: np.ndarray, duration: float, period: float
) -> Trajectory:
    """The minimum-jerk move from ``current`` at ``velocity`` to ``target`` at rest over ``duration``
    s, sampled at most ``period`` apart from 0, its end (where the path takes over) left out."""
    count = max(1, int(np.ceil(duration / period - 1e-9)))
    times = np.arange(count) / count * duration
    distance = np.asarray(target, dtype=float) - current
    moved = [_approach_at(times, distance, velocity, duration, order) for order in (0, 1, 2)]
    return Trajectory(times, current + moved[0], moved[1], moved[2])


def lead_in(path: TimedPath, lead: float, current: np.ndarray) -> TimedPath:
    """``path`` with its first point due ``lead`` s after a first point at the joints ``current``."""
    times = np.concatenate([[0.0], path.times + lead])
    return TimedPath(times, np.vstack([current, path.points]), path.duration + lead)


def plan_from(
    path: TimedPath,
    elapsed: float,
    joint_names: Sequence[str],
    current: np.ndarray,
    velocity: np.ndarray | None,
    period: float,
    hold: float = 0.0,
    delay: float = 0.0,
    safety: SafetyConfig | None = None,
) -> Trajectory:
    """The trajectory on the stamp's clock from ``elapsed`` s on, held at its goal until ``elapsed + hold``.

    ``path`` runs from its first point, due ``delay`` s after the stamp (its ``time_from_start``).
    ``current`` are the joints at ``elapsed``; the trajectory starts there (``time_from_start``
    ``elapsed``). Once the first point is due, it follows the part of the path still ahead (one
    DMP, as it always did). Before, when the first point is due ``SETTLE`` s or more ahead, or
    sooner than the speed limits allow, it approaches the first point (minimum jerk from
    ``current``, ``velocity`` brought to rest within ``SETTLE`` s), reached at ``delay``, and then
    follows the path planned as one due at 0 from that point; a first point due sooner is one DMP
    from ``current`` through the path shifted by the lead (``lead_in``), smooth however short the
    lead. A controller reads the times from the path's stamp: a trajectory planned from 0 and sent
    ``elapsed`` s late would have its motion behind it, and the controller would jump to wherever it
    should be by then; one planned from the first point would run ``delay`` s early.

    The approach lasts at least one ``period`` (a shorter one would be a jump), and with
    ``safety``'s speed limits at least the shortest time they allow: the first point is then reached
    late and the path follows from there, on time relative to it (limit_mode ``clamp``; the path
    itself is slowed on its own, the approach left as it is), or the path is refused, the
    approach named (``refuse``: ``PlanningError``).
    """
    start = max(elapsed, 0.0)
    lead = delay - start
    if lead <= 0:
        planned = plan_trajectory(still_ahead(path, -lead), joint_names, current, velocity, period)
    else:
        planned = _before_first_point(path, lead, joint_names, current, velocity, period, safety)
    trajectory = Trajectory(planned.times + start, planned.positions, planned.velocities, planned.accelerations)
    return held_until(trajectory, start + hold)


def _before_first_point(
    path: TimedPath,
    lead: float,
    joint_names: Sequence[str],
    current: np.ndarray,
    velocity: np.ndarray | None,
    period: float,
    safety: SafetyConfig | None,
) -> Trajectory:
    """``plan_from``'s trajectory from 0 for a first point due ``lead`` > 0 s ahead: one DMP through
    ``lead_in`` when that is soon and within the limits, else the approach and then the path."""
    current = np.asarray(current, dtype=float)
    moving = np.zeros_like(current) if velocity is None or not np.all(np.isfinite(velocity)) else velocity
    first = path.points[0]
    if first.shape != current.shape:
        raise PlanningError(f"the current joints {current.tolist()} are not one value per joint of the path")
    speed = safety.limits.for_joints(joint_names)[2] if safety is not None else np.full(len(current), np.inf)
    duration = approach_duration(first - current, moving, lead, speed)
    if lead < SETTLE and duration <= lead:  # soon, and the limits allow it: one DMP, as for a lead of 0
        return plan_trajectory(lead_in(path, lead, current), joint_names, current, velocity, period)
    if duration > lead and safety is not None and safety.mode == "refuse":
        needs = [approach_duration(first[[j]] - current[[j]], moving[[j]], lead, speed[[j]]) for j in range(len(first))]
        joint = int(np.argmax(needs))  # the joint whose move needs the longest, its velocity counted
        raise PlanningError(
            f"the approach to the first point is too fast: {joint_names[joint]} moves "
            f"{abs(first[joint] - current[joint]):.6g} in the {lead:.6g} s before it is due, which needs "
            f"{needs[joint]:.6g} s at its limit {speed[joint]:.6g} (limit_mode refuse)"
        )
    duration = max(duration, period)
    if duration / period > MAX_TRAJECTORY_POINTS:  # speed limits near 0 stretch it without bound
        raise PlanningError(
            f"the approach to the first point would take {duration:.6g} s at the speed limits: "
            f"{duration / period:.6g} points at the output period, more than {MAX_TRAJECTORY_POINTS}"
        )
    tail = plan_trajectory(path, joint_names, first, None, period)
    if safety is not None and safety.mode == "clamp":
        tail = limit_trajectory(tail, joint_names, safety.limits)  # here, not with the approach
    moved = approach(current, moving, first, duration, period)
    return Trajectory(
        np.concatenate([moved.times, tail.times + duration]),
        np.vstack([moved.positions, tail.positions]),
        np.vstack([moved.velocities, tail.velocities]),
        np.vstack([moved.accelerations, tail.accelerations]),
    )


def held_until(trajectory: Trajectory, end: float) -> Trajectory:
    """The trajectory with its goal held at rest until ``end`` seconds, if it ends before then.

    A path answered late would end in the past, which a trajectory controller refuses.
    """
    if trajectory.times[-1] >= end:
        return trajectory
    joints = trajectory.positions.shape[1]
    return Trajectory(
        np.append(trajectory.times, end),
        np.vstack([trajectory.positions, trajectory.positions[-1]]),
        np.vstack([trajectory.velocities, np.zeros(joints)]),
        np.vstack([trajectory.accelerations, np.zeros(joints)]),
    )
