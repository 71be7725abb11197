"""What every trajectory sent to the robot must satisfy, and how one is made to (or refused).

A safe trajectory has no NaN or infinite value, strictly increasing ``time_from_start``, zero
velocity at its last point, positions and velocities within the joint limits, and a first point
within ``max_start_step`` of the joints it starts from (no jump). ``make_safe`` either clamps a
trajectory into the limits (time scaling for speed, clipping for position) or, in ``refuse`` mode,
refuses any that is outside them; both then check the result and refuse what still fails.
``start_state`` gives the joints it starts from: as measured, moved on at velocities within the
speed limits (clipped, or refused), so the start too is no further from them than the limits allow.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hdb_collab.core.trajectory import Trajectory
from hdb_collab.live.controller import (
    ANY_JOINT,
    FLOAT_EPSILON,
    JointLimits,
    check_joint_trajectory,
    implied_speed,
    limit_trajectory,
)

SAFETY_MODES = ("clamp", "refuse")
TOLERANCE = 1e-9  # joint units of slack on a position bound
# Joint units (rad, m), or per second: beyond any robot's joints. A larger finite value is no
# measurement or plan, and planning overflows on it (time scaling squared 1e200 / 5 rad/s).
MAX_MAGNITUDE = 1e9


class UnsafeTrajectory(ValueError):
    """A trajectory that must not be sent; the message lists every reason."""


class UnsafeStart(ValueError):
    """Joints no trajectory may start from (the message names the joint and why)."""


@dataclass(frozen=True)
class SafetyConfig:
    """Joint limits, what to do with a trajectory outside them, and the largest start step allowed."""

    limits: JointLimits = field(default_factory=JointLimits)
    mode: str = "clamp"
    max_start_step: float = 0.1  # joint units (rad or m): |first point - current joints| per joint

    def __post_init__(self) -> None:
        if self.mode not in SAFETY_MODES:
            raise ValueError(f"limit_mode must be one of {list(SAFETY_MODES)}, got {self.mode!r}")
        if not (self.max_start_step > 0):
            raise ValueError(f"max_start_step must be positive (inf: unchecked), got {self.max_start_step}")


def beyond_magnitude(field: str, joint_names: Sequence[str], values: np.ndarray) -> str | None:
    """The first finite value of ``values`` ``(J,)`` or ``(K, J)`` beyond ``MAX_MAGNITUDE``, named
    by joint (and point), or None."""
    values = np.asarray(values, dtype=float)
    huge = np.argwhere(np.isfinite(values) & (np.abs(values) > MAX_MAGNITUDE))
    if len(huge) == 0:
        return None
    where = tuple(huge[0])
    point = f" at point {where[0]}" if values.ndim == 2 else ""
    return f"{joint_names[where[-1]]} {field} {values[where]:.6g}{point} is beyond ±{MAX_MAGNITUDE:.6g}, no joint's"


def state_beyond_magnitude(
    joint_names: Sequence[str], positions: np.ndarray, velocities: np.ndarray | None
) -> str | None:
    """``beyond_magnitude`` of a joint state: its positions', then its velocities' (None: unmeasured)."""
    for name, values in (("position", positions), ("velocity", velocities)):
        if values is not None and (problem := beyond_magnitude(name, joint_names, values)):
            return problem
    return None


def unlimited_speeds(limits: JointLimits) -> list[str]:
    """The entries of ``limits`` (joint names; ``*``: any joint not named) with no speed limit.

    Such a joint's measured velocity is trusted whatever it is: a spike of 50 rad/s, measured 5 ms
    before the stamp, moved the start 0.25 rad and sent a path to 1 rad out to 4.6 rad
    (``test_safety.py``), where a 5 rad/s limit keeps it within 0.5 rad of the path.
    """
    return [name for name, speed in zip(limits.joint_names, limits.max_velocity, strict=True) if not np.isfinite(speed)]


def unnamed_joints(limits: JointLimits, joint_names: Sequence[str]) -> list[str]:
    """The joints of ``joint_names`` that ``limits`` neither names nor covers by ``*``.

    No position or speed limit applies to them, and ``unlimited_speeds``, which knows only the
    entries of ``limits``, cannot name them before a path does.
    """
    if ANY_JOINT in limits.joint_names:
        return []
    return [name for name in joint_names if name not in limits.joint_names]


def over_limit(speed: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Which speeds ``(J,)`` are over their limits, beyond what time scaling rounds to."""
    return speed > limit * (1 + 1e-6) + FLOAT_EPSILON


def start_state(
    joint_names: Sequence[str],
    positions: np.ndarray,
    velocities: np.ndarray | None,
    ahead: float | np.ndarray,
    config: SafetyConfig,
) -> tuple[np.ndarray, np.ndarray | None, str]:
    """The joints measured at ``positions`` ``(J,)`` moved on ``ahead`` s (one for all, or each
    joint its own ``(J,)``) at ``velocities`` ``(J,)`` (None, or not finite: not moved, None), those
    velocities, within the speed limits, and what was clipped ("" if nothing).

    A velocity over its limit (a spike in the measurement) is clipped to it (``clamp``) or refused
    (``refuse``): moved on at 50 rad/s for 0.1 s, the trajectory started 5 rad from the joints. So
    the start is within the limits' speed times ``|ahead|`` of the joints as measured. Raises
    ``UnsafeStart`` for that refusal and for a value beyond ``MAX_MAGNITUDE``.
    """
    positions = np.asarray(positions, dtype=float)
    if velocities is not None and not np.all(np.isfinite(velocities)):
        velocities = None
    if (problem := state_beyond_magnitude(joint_names, positions, velocities)) is not None:
        raise UnsafeStart(problem)
    if velocities is None:
        return positions, None, ""
    velocities = np.asarray(velocities, dtype=float)
    speed = config.limits.for_joints(joint_names)[2]
    over = np.flatnonzero(over_limit(np.abs(velocities), speed))
    clipped = ", ".join(f"{joint_names[j]} velocity {velocities[j]:.6g} over its limit {speed[j]:.6g}" for j in over)
    if clipped and config.mode == "refuse":
        raise UnsafeStart(f"{clipped} (limit_mode refuse)")
    if clipped:
        velocities = np.clip(velocities, -speed, speed)
    return positions + velocities * ahead, velocities, clipped


def safety_problems(
    joint_names: Sequence[str],
    times: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray | None,
    current: np.ndarray,
    config: SafetyConfig,
) -> list[str]:
    """Every reason the trajectory is unsafe (empty when it may be sent)."""
    problems = check_joint_trajectory(joint_names, times, positions, velocities)
    if problems:
        return problems
    times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
    low, high, speed = config.limits.for_joints(joint_names)
    if config.limits.bounds_positions(joint_names):
        below, above = positions < low - TOLERANCE, positions > high + TOLERANCE  # clipping is exact
        for joint, name in enumerate(joint_names):
            if below[:, joint].any() or above[:, joint].any():
                worst = positions[:, joint].min() if below[:, joint].any() else positions[:, joint].max()
                problems.append(f"{name} position {worst:.6g} outside [{low[joint]:.6g}, {high[joint]:.6g}]")
    if config.limits.bounds_speed(joint_names):  # finite times and positions: no speed exceeds infinity
        declared = np.max(np.abs(velocities), axis=0) if velocities is not None else np.zeros(len(joint_names))
        peak = np.maximum(declared, implied_speed(times, positions))
        for joint, name in enumerate(joint_names):
            if over_limit(peak[joint], speed[joint]):
                problems.append(f"{name} speed {peak[joint]:.6g} over its limit {speed[joint]:.6g}")
    current = np.asarray(current, dtype=float)
    if current.shape != (len(joint_names),) or not np.all(np.isfinite(current)):
        problems.append(f"the current joints {current.tolist()} are not one finite value per joint")
    else:
        step = np.abs(positions[0] - current)
        for joint in np.flatnonzero(step > config.max_start_step):
            problems.append(
                f"{joint_names[joint]} first point {positions[0, joint]:.6g} jumps {step[joint]:.6g} from the "
                f"current {current[joint]:.6g} (max_start_step {config.max_start_step:.6g})"
            )
    return problems


def make_safe(
    trajectory: Trajectory, joint_names: Sequence[str], current: np.ndarray, config: SafetyConfig
) -> Trajectory:
    """The trajectory within the limits (``clamp``) or unchanged if already within them; else ``UnsafeTrajectory``."""
    for name in ("times", "positions", "velocities"):
        if not np.all(np.isfinite(getattr(trajectory, name))):
            raise UnsafeTrajectory(f"trajectory refused: its {name} contain NaN or infinite values")
    if config.mode == "clamp":
        trajectory = limit_trajectory(trajectory, joint_names, config.limits)
    problems = safety_problems(
        joint_names, trajectory.times, trajectory.positions, trajectory.velocities, current, config
    )
    if problems:
        raise UnsafeTrajectory("trajectory refused: " + "; ".join(problems))
    return trajectory
