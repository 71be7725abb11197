"""Timed paths (what a method answers) and trajectories (what the robot is sent)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def at_phase(positions: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Positions ``(T, k)`` of a uniformly sampled series read at normalised times ``phase`` in [0, 1]."""
    grid = np.linspace(0.0, 1.0, positions.shape[0])
    return np.column_stack([np.interp(phase, grid, column) for column in positions.T])


def _readonly(array: object) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class TimedPath:
    """Via points ``(P, d)`` reached at ``times`` ``(P,)`` (from 0, rising), held until ``duration``."""

    times: np.ndarray
    points: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        times, points = _readonly(self.times), _readonly(self.points)
        if times.ndim != 1 or points.ndim != 2 or points.shape[0] != times.shape[0] or times.shape[0] < 1:
            raise ValueError(f"a timed path needs times (P,) and points (P, d), got {times.shape} and {points.shape}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(points)) and np.isfinite(self.duration)):
            raise ValueError("a timed path must be finite")
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise ValueError("a timed path's times must start at 0 and rise strictly")
        if self.duration < times[-1]:
            raise ValueError(f"duration {self.duration} ends before the last via point at {times[-1]}")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "duration", float(self.duration))

    @property
    def goal(self) -> np.ndarray:
        return self.points[-1]

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Piecewise-linear positions ``(len(times), d)``; held at the ends."""
        times = np.asarray(times, dtype=float)
        return np.stack([np.interp(times, self.times, column) for column in self.points.T], axis=1)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Positions, velocities and accelerations ``(K, d)`` at ``times`` ``(K,)`` from 0."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    def __post_init__(self) -> None:
        for field in ("times", "positions", "velocities", "accelerations"):
            object.__setattr__(self, field, _readonly(getattr(self, field)))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def as_path(self) -> TimedPath:
        """The trajectory's positions as a timed path (to re-encode it from another start)."""
        return TimedPath(self.times - self.times[0], self.positions, self.duration - self.times[0])
