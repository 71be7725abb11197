"""What ros2_control's joint_trajectory_controller accepts, and joint limits that make a trajectory fit.

The checks mirror the controller's ``validate_trajectory_msg`` (default parameters): joint names
set, known and distinct; at least one point; ``time_from_start`` strictly increasing; one position
per joint; velocities and accelerations empty or one per joint; no effort; zero velocity at the
last point; with a non-zero header stamp, the trajectory must not end in the past. NaN is checked
too (the controller would pass it on to the hardware).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hdb_collab.core.demonstrations import first_repeated
from hdb_collab.core.trajectory import Trajectory

MAX_SECONDS = 2.0**31  # a Duration's int32 seconds: time scaled past it would be sent garbled
FLOAT_EPSILON = float(np.finfo(np.float32).eps)  # the controller's zero for the final velocity
ANY_JOINT = "*"


def check_joint_trajectory(
    joint_names: Sequence[str],
    times: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray | None = None,
    accelerations: np.ndarray | None = None,
    *,
    controller_joints: Sequence[str] | None = None,
    stamp: float = 0.0,
    now: float | None = None,
    field_lengths: np.ndarray | None = None,
) -> list[str]:
    """Every reason the controller would reject this trajectory (empty when it is accepted).

    ``times`` ``(K,)`` are the points' ``time_from_start`` in seconds, ``positions`` ``(K, J)``;
    ``stamp`` and ``now`` are seconds on one clock (``stamp`` 0 means "start now").
    ``field_lengths`` ``(K, 4)``, a received message's count of positions, velocities,
    accelerations and effort per point (``DecodedTrajectory.field_lengths``), is checked too:
    a decoder drops what it cannot use, the controller rejects it.
    """
    problems: list[str] = []
    names = list(joint_names)
    if not names:
        problems.append("empty joint names")
    if (repeated := first_repeated(names)) is not None:
        problems.append(f"repeated joint name {repeated!r} in {names}")
    if controller_joints is not None:
        unknown = [name for name in names if name not in controller_joints]
        if unknown:
            problems.append(f"joints {unknown} are not the controller's joints {list(controller_joints)}")
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.shape[0] == 0:
        return problems + ["no points"]
    if not np.all(np.isfinite(times)):
        problems.append("time_from_start contain NaN or infinite values")
    elif np.any(np.diff(times) <= 0):
        bad = int(np.flatnonzero(np.diff(times) <= 0)[0])
        problems.append(f"time_from_start not strictly increasing between points {bad} and {bad + 1}")
    if np.any(times < 0):
        problems.append("negative time_from_start")
    if np.any(times >= MAX_SECONDS):
        problems.append(f"time_from_start {np.max(times):.6g} s beyond a message's range (2^31 s)")
    for field, values, required in (
        ("positions", positions, True),
        ("velocities", velocities, False),
        ("accelerations", accelerations, False),
    ):
        if values is None:
            if required:
                problems.append(f"no {field}")
            continue
        values = np.asarray(values, dtype=float)
        if values.shape != (times.shape[0], len(names)):
            problems.append(f"{field} have shape {values.shape}, expected ({times.shape[0]}, {len(names)})")
        elif not np.all(np.isfinite(values)):
            problems.append(f"{field} contain NaN or infinite values")
    if field_lengths is not None:
        counts = np.asarray(field_lengths)
        for column, field in ((1, "velocities"), (2, "accelerations")):
            wrong = np.flatnonzero((counts[:, column] != 0) & (counts[:, column] != len(names)))
            if wrong.size:
                k = int(wrong[0])
                problems.append(f"point {k} has {int(counts[k, column])} {field} for {len(names)} joints")
        if np.any(counts[:, 3] != 0):
            problems.append(f"point {int(np.flatnonzero(counts[:, 3])[0])} has effort, which is not supported")
    if velocities is not None and np.asarray(velocities).shape[:1] == times.shape:
        last = np.abs(np.asarray(velocities, dtype=float)[-1])
        if np.any(~(last <= FLOAT_EPSILON)):
            problems.append(f"velocity of the last point is not zero: {last.tolist()}")
    if stamp != 0.0 and now is not None and stamp + times[-1] < now:
        problems.append(f"the trajectory ends in the past ({stamp + times[-1]:.6f} < {now:.6f})")
    return problems


@dataclass(frozen=True)
class JointLimits:
    """Position bounds and speed limit per joint name; ``*`` gives the values for joints not named."""

    joint_names: tuple[str, ...] = (ANY_JOINT,)
    position_min: tuple[float, ...] = (-np.inf,)
    position_max: tuple[float, ...] = (np.inf,)
    max_velocity: tuple[float, ...] = (np.inf,)

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        for field in ("position_min", "position_max", "max_velocity"):
            values = tuple(float(v) for v in getattr(self, field))
            if len(values) != n:
                raise ValueError(f"{field} has {len(values)} values for {n} limit joint names {list(self.joint_names)}")
            object.__setattr__(self, field, values)
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        if (repeated := first_repeated(self.joint_names)) is not None:
            raise ValueError(f"limit joint names repeat {repeated!r}: {list(self.joint_names)}")
        low, high, speed = (np.array(getattr(self, f)) for f in ("position_min", "position_max", "max_velocity"))
        if np.any(np.isnan(low)) or np.any(np.isnan(high)) or np.any(low > high):
            raise ValueError("position_min must not exceed position_max")
        if np.any(~(speed > 0)):
            raise ValueError("max_velocity must be positive (inf for no limit)")

    def for_joints(self, joints: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(low, high, max_velocity)`` read-only arrays ``(J,)`` for ``joints`` (unlimited where
        nothing applies); made once per joint list."""
        return _limits_for(self, tuple(joints))

    def bounds_positions(self, joints: Sequence[str]) -> bool:
        """Whether any of ``joints`` has a finite position bound."""
        return _bounded(self, tuple(joints))[0]

    def bounds_speed(self, joints: Sequence[str]) -> bool:
        """Whether any of ``joints`` has a finite speed limit."""
        return _bounded(self, tuple(joints))[1]


@lru_cache(maxsize=64)
def _limits_for(limits: JointLimits, joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    index = {name: i for i, name in enumerate(limits.joint_names)}
    default = index.get(ANY_JOINT)
    rows = [index.get(name, default) for name in joints]

    def pick(values: tuple[float, ...], fallback: float) -> np.ndarray:
        picked = np.array([fallback if row is None else values[row] for row in rows], dtype=float)
        picked.setflags(write=False)
        return picked

    return pick(limits.position_min, -np.inf), pick(limits.position_max, np.inf), pick(limits.max_velocity, np.inf)


@lru_cache(maxsize=64)
def _bounded(limits: JointLimits, joints: tuple[str, ...]) -> tuple[bool, bool]:
    """Whether any of ``joints`` has a finite position bound, and a finite speed limit (once per joint list)."""
    low, high, speed = _limits_for(limits, joints)
    return bool(np.isfinite(low).any() or np.isfinite(high).any()), bool(np.isfinite(speed).any())


def implied_speed(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The largest speed per joint ``(J,)`` the positions imply between consecutive points."""
    times, positions = np.asarray(times, dtype=float), np.asarray(positions, dtype=float)
    if len(times) < 2:
        return np.zeros(positions.shape[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        speeds = np.abs(np.diff(positions, axis=0)) / np.diff(times)[:, None]
    return np.max(np.where(np.isfinite(speeds), speeds, np.inf), axis=0)


def limit_trajectory(trajectory: Trajectory, joints: Sequence[str], limits: JointLimits) -> Trajectory:
    """Slow the trajectory down until no speed is over its limit, then clip positions to their bounds.

    The speed is the larger of the points' velocities and the speed their positions imply between
    points. Time scaling keeps the path and divides velocities by the factor (accelerations by its
    square) from the first point's time on, so the trajectory still starts when it did; a clipped
    sample is held at the bound with zero velocity.
    """
    if not (limits.bounds_positions(joints) or limits.bounds_speed(joints)):
        return trajectory  # nothing to slow down or clip
    low, high, speed = limits.for_joints(joints)
    times = trajectory.times
    velocities, accelerations = trajectory.velocities, trajectory.accelerations
    declared = np.max(np.abs(velocities), axis=0) if velocities.size else np.zeros(len(joints))
    peak = np.maximum(declared, implied_speed(times, trajectory.positions))
    with np.errstate(over="ignore", invalid="ignore"):  # past a float's range: inf (inf times are refused)
        factor = np.max(np.where(np.isfinite(speed), peak / speed, 0.0), initial=1.0)
        if factor > 1.0:
            factor *= 1 + 1e-9  # rounding must not leave a speed a hair over its limit
            times = times[0] + (times - times[0]) * factor
            velocities, accelerations = velocities / factor, accelerations / factor**2
    positions = np.clip(trajectory.positions, low, high)
    clipped = positions != trajectory.positions
    if clipped.any():
        velocities = np.where(clipped, 0.0, velocities)
        accelerations = np.where(clipped, 0.0, accelerations)
    return Trajectory(times, positions, velocities, accelerations)
