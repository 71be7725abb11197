"""Small helpers the data sets share: reading a series at normalised times, the minimum-jerk step."""

from __future__ import annotations

import numpy as np


def at_phase(positions: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Positions ``(T, k)`` of a uniformly sampled series read at normalised times ``phase`` in [0, 1]."""
    grid = np.linspace(0.0, 1.0, positions.shape[0])
    return np.column_stack([np.interp(phase, grid, column) for column in positions.T])


def min_jerk(u: np.ndarray) -> np.ndarray:
    """The minimum-jerk step ``10 u^3 - 15 u^4 + 6 u^5`` of ``u`` clipped to [0, 1].

    It rises from 0 to 1 with zero velocity and acceleration at both ends.
    """
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
