"""Demonstrations: time-aligned human and robot state series sampled at one period.

A state vector interleaves positions and velocities, ``[p_1, v_1, ..., p_k, v_k]``, for the
human (Cartesian axes) and for the robot (joints) alike.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np


class DemonstrationError(ValueError):
    """A demonstration, or a set of them, is not usable; the message names the demo and field."""


def state_vectors(positions: np.ndarray, period: float) -> np.ndarray:
    """Interleave positions ``(T, k)`` with their central-difference velocities: ``(T, 2k)``."""
    positions = np.asarray(positions, dtype=float)
    velocities = np.gradient(positions, period, axis=0)
    states = np.empty((positions.shape[0], 2 * positions.shape[1]))
    states[:, 0::2] = positions
    states[:, 1::2] = velocities
    return states


def positions_of(states: np.ndarray) -> np.ndarray:
    """The position columns ``(..., k)`` of state vectors ``(..., 2k)``."""
    return np.asarray(states)[..., 0::2]


def first_repeated(values: Iterable[object]) -> object | None:
    """The first value met a second time in ``values``, or ``None`` when every one is distinct."""
    seen: set[object] = set()
    for value in values:
        if value in seen:
            return value
        seen.add(value)
    return None


def checked_state(state: object, size: int, what: str) -> np.ndarray:
    """``state`` as a finite float vector ``(size,)`` of its own, else ``ValueError`` naming ``what`` it is.

    A copy: a method keeping the state (IP keeps every observation) must not keep a view of the
    caller's array, which a caller refilling one buffer per sample changes under it.
    """
    array = np.array(state, dtype=float)
    if array.shape != (size,):
        raise ValueError(f"{what} has shape {array.shape}, expected ({size},)")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} contains NaN or infinite values")
    return array


# A squared distance a method may take: sums of up to 1e8 of them (IP's time warping adds one per
# observed sample and phase) stay finite.
MAX_SQUARED_DISTANCE = 1e300


def checked_distance(standardised: np.ndarray, what: str) -> np.ndarray:
    """``standardised`` unless its squared norm is over ``MAX_SQUARED_DISTANCE``, else ``ValueError``
    naming ``what``.

    A state some 1e154 standard deviations from the data is finite, but no squared distance to it
    is: every distance would be inf, and the methods' beliefs NaN. Somewhat nearer, IP's warping
    costs overflowed all the same (4e153 away: a phase of 0, and a ZeroDivisionError at every answer).
    """
    # Python floats overflow to inf without a warning; np.errstate would cost ten times as much per sample.
    if not sum(value * value for value in standardised.tolist()) <= MAX_SQUARED_DISTANCE:
        raise ValueError(f"{what} is too far from the demonstrations to compare (its squared distance overflows)")
    return standardised


# Beyond this magnitude a squared difference overflows (variances, distances): a demonstration that
# large was accepted and its model failed later, in words that did not say why.
MAX_MAGNITUDE = 1e150


def _check_states(name: str, field: str, states: object, names: Sequence[str]) -> np.ndarray:
    """``states`` as a read-only float array of the demonstration's own (the caller's stays writable)."""
    array = np.array(states, dtype=float)
    if array.ndim != 2:
        raise DemonstrationError(f"demonstration {name!r}: {field} must be 2-D (T, d), got shape {array.shape}")
    if array.shape[1] != 2 * len(names):
        raise DemonstrationError(
            f"demonstration {name!r}: {field} has {array.shape[1]} columns, expected {2 * len(names)} "
            f"(position and velocity of {list(names)})"
        )
    if array.shape[0] < 2:
        raise DemonstrationError(f"demonstration {name!r}: {field} has {array.shape[0]} sample(s), needs at least 2")
    _check_finite(name, field, array)
    if (largest := float(np.abs(array).max())) > MAX_MAGNITUDE:
        row, col = np.unravel_index(int(np.abs(array).argmax()), array.shape)
        raise DemonstrationError(
            f"demonstration {name!r}: {field} has a value of magnitude {largest:.3g} (sample {row}, column "
            f"{col}), above {MAX_MAGNITUDE:g}: its squared differences overflow"
        )
    array.setflags(write=False)
    return array


def _check_period(name: str, period: float) -> None:
    if not (np.isfinite(period) and period > 0):
        raise DemonstrationError(f"demonstration {name!r}: period must be positive and finite, got {period}")


def _check_finite(name: str, field: str, array: np.ndarray) -> None:
    bad = ~np.isfinite(array)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DemonstrationError(
            f"demonstration {name!r}: {field} has {int(bad.sum())} non-finite value(s), "
            f"first at sample {row}, column {col}"
        )


@dataclass(frozen=True)
class Demonstration:
    """One human-robot demonstration: states ``(T, 2 * len(axes))`` and ``(T, 2 * len(joints))``.

    ``task`` names the collaborative task it demonstrates, for databases holding several.
    """

    name: str
    human: np.ndarray
    robot: np.ndarray
    period: float
    human_axes: tuple[str, ...]
    joint_names: tuple[str, ...]
    task: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "human_axes", tuple(self.human_axes))
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        if not self.human_axes or not self.joint_names:
            raise DemonstrationError(f"demonstration {self.name!r}: human_axes and joint_names must not be empty")
        for field, names in (("human_axes", self.human_axes), ("joint_names", self.joint_names)):
            if (repeated := first_repeated(names)) is not None:
                raise DemonstrationError(f"demonstration {self.name!r}: {field} names {repeated!r} more than once")
        _check_period(self.name, self.period)
        human = _check_states(self.name, "human states", self.human, self.human_axes)
        robot = _check_states(self.name, "robot states", self.robot, self.joint_names)
        if human.shape[0] != robot.shape[0]:
            raise DemonstrationError(
                f"demonstration {self.name!r}: human states have {human.shape[0]} samples but robot states "
                f"{robot.shape[0]}; they must be time-aligned"
            )
        object.__setattr__(self, "human", human)
        object.__setattr__(self, "robot", robot)

    @classmethod
    def from_positions(
        cls,
        name: str,
        human_positions: np.ndarray,
        robot_positions: np.ndarray,
        period: float,
        human_axes: Sequence[str],
        joint_names: Sequence[str],
        task: str = "",
    ) -> Demonstration:
        """Build from positions only; velocities come from central differences at ``period``."""
        _check_period(name, period)  # before the differences divide by it
        for field, positions in (("human positions", human_positions), ("robot positions", robot_positions)):
            array = np.asarray(positions, dtype=float)
            if array.ndim != 2 or array.shape[0] < 2:
                raise DemonstrationError(
                    f"demonstration {name!r}: {field} must be (T >= 2, k), got shape {array.shape}"
                )
            _check_finite(name, field, array)  # before the differences spread it to the velocities
        return cls(
            name=name,
            human=state_vectors(human_positions, period),
            robot=state_vectors(robot_positions, period),
            period=float(period),
            human_axes=tuple(human_axes),
            joint_names=tuple(joint_names),
            task=task,
        )

    def __len__(self) -> int:
        return self.human.shape[0]

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, in seconds."""
        return (len(self) - 1) * self.period

    @property
    def human_positions(self) -> np.ndarray:
        return positions_of(self.human)

    @property
    def robot_positions(self) -> np.ndarray:
        return positions_of(self.robot)


def check_consistent(demos: Sequence[Demonstration], *, period_rtol: float = 1e-6) -> None:
    """Raise DemonstrationError unless all demos share axes, joints and sample period."""
    if len(demos) == 0:
        raise DemonstrationError("no demonstrations given")
    first = demos[0]
    for demo in demos[1:]:
        if demo.human_axes != first.human_axes:
            raise DemonstrationError(
                f"demonstration {demo.name!r}: human axes {list(demo.human_axes)} differ from "
                f"{list(first.human_axes)} of demonstration {first.name!r}"
            )
        if demo.joint_names != first.joint_names:
            raise DemonstrationError(
                f"demonstration {demo.name!r}: joint names {list(demo.joint_names)} differ from "
                f"{list(first.joint_names)} of demonstration {first.name!r}"
            )
        if not np.isclose(demo.period, first.period, rtol=period_rtol, atol=0.0):
            raise DemonstrationError(
                f"demonstration {demo.name!r}: period {demo.period} differs from {first.period} of "
                f"demonstration {first.name!r}; resample all demonstrations to one period"
            )
