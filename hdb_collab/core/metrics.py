"""Errors between trajectories: arc-length reparametrisation and point-wise mean squared error."""

from __future__ import annotations

import numpy as np


def arc_length_resample(points: np.ndarray, n: int = 100) -> np.ndarray:
    """``n`` points ``(n, d)`` evenly spaced along the polyline ``points (M, d)``.

    Arc length ignores timing, so a slow and a fast execution of one shape compare equal.
    """
    points = _trajectory(points, "points")
    if n < 1:
        raise ValueError(f"n must be at least 1 point, got {n}")
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    moving = np.concatenate([[True], steps > 0])
    points, s = points[moving], np.concatenate([[0.0], np.cumsum(steps[steps > 0])])
    if s[-1] == 0.0:
        return np.repeat(points[:1], n, axis=0)
    targets = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(targets, s, column) for column in points.T], axis=1)


def arc_length_mse(a: np.ndarray, b: np.ndarray, n: int = 100) -> float:
    """Mean over ``n`` arc-length points of the squared distance between two trajectories."""
    _same_dimensions(a, b)
    difference = arc_length_resample(a, n) - arc_length_resample(b, n)
    return float(np.mean(np.sum(difference**2, axis=1)))


def time_aligned_mse(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared distance at equal time steps; the shorter series is held at its end."""
    a, b = _same_dimensions(a, b)
    n = max(a.shape[0], b.shape[0])
    return float(np.mean(np.sum((_held(a, n) - _held(b, n)) ** 2, axis=1)))


def _held(x: np.ndarray, n: int) -> np.ndarray:
    """``x`` extended to ``n`` rows by repeating its last row."""
    return np.concatenate([x, np.repeat(x[-1:], n - x.shape[0], axis=0)])


def _trajectory(points: object, name: str) -> np.ndarray:
    """``points`` as a finite ``(M >= 1, d)`` float array, else ``ValueError`` naming it."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[0] < 1:
        raise ValueError(f"{name} must be (M >= 1, d), got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{name} has NaN or infinite values")
    return points


def _same_dimensions(a: object, b: object) -> tuple[np.ndarray, np.ndarray]:
    """Both trajectories checked, and of one dimension ``d``."""
    a, b = _trajectory(a, "trajectory a"), _trajectory(b, "trajectory b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"trajectories of different dimensions compared: {a.shape[1]} and {b.shape[1]}")
    return a, b
