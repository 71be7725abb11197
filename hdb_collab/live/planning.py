"""From a timed robot path to the trajectory sent to the robot: DMP synthesis, then joint limits."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdb_collab.core.synthesis import synthesise
from hdb_collab.core.trajectory import TimedPath, Trajectory
from hdb_collab.live.controller import JointLimits, limit_trajectory

# Seconds between trajectory points: joint_trajectory_controller splines between them, and rclpy
# builds a message point by point, so fewer points keep the synthesiser ahead of the stream.
DEFAULT_OUTPUT_PERIOD = 0.05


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
    ``time_from_start`` (a point due before the stamp), or ending more than ``max_duration``
    seconds after its stamp (the planning time and the trajectory grow with that);
    ``ValueError`` for what ``TimedPath`` refuses (NaN, times not rising).
    """
    names = list(joint_names)
    if not names:
        raise PathError("the path has no joint names")
    if len(set(names)) != len(names):
        raise PathError(f"the path's joint names repeat: {names}")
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
    return TimedPath(times - delay, points, end - delay), delay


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


def ahead_of_stamp(path: TimedPath, delay: float, start: float, current: np.ndarray) -> TimedPath:
    """What is still to run ``start`` s after the stamp of ``path``, whose first point is due ``delay``
    s after it, from 0.

    Before the first point is due, the robot goes from ``current`` (its joints at ``start``) to it,
    reached at ``delay``, as joint_trajectory_controller goes from the state it has when a
    trajectory arrives; once it is due, the part of the path still ahead.
    """
    lead = delay - start
    if lead <= 0:
        return still_ahead(path, -lead)
    times = np.concatenate([[0.0], path.times + lead])
    points = np.vstack([np.asarray(current, dtype=float), path.points])
    return TimedPath(times, points, path.duration + lead)


def plan_from(
    path: TimedPath,
    elapsed: float,
    joint_names: Sequence[str],
    current: np.ndarray,
    velocity: np.ndarray | None,
    period: float,
    hold: float = 0.0,
    delay: float = 0.0,
) -> Trajectory:
    """The trajectory on the stamp's clock from ``elapsed`` s on, held at its goal until ``elapsed + hold``.

    ``path`` runs from its first point, due ``delay`` s after the stamp (its ``time_from_start``).
    ``current`` are the joints at ``elapsed``; the trajectory starts there (``time_from_start``
    ``elapsed``), reaches the first point at ``delay`` if that is still to come, and follows the
    part of the path still ahead. A controller reads the times from the path's stamp: a
    trajectory planned from 0 and sent ``elapsed`` s late would have its motion behind it, and the
    controller would jump to wherever it should be by then; one planned from the first point
    would run ``delay`` s early.
    """
    start = max(elapsed, 0.0)
    ahead = ahead_of_stamp(path, delay, start, current)
    planned = plan_trajectory(ahead, joint_names, current, velocity, period)
    trajectory = Trajectory(planned.times + start, planned.positions, planned.velocities, planned.accelerations)
    return held_until(trajectory, start + hold)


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
