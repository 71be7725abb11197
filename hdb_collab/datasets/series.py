"""The minimum-jerk step the data sets share (reading a series at normalised times: ``core.trajectory.at_phase``)."""

from __future__ import annotations

import numpy as np


def min_jerk(u: np.ndarray) -> np.ndarray:
    """The minimum-jerk step ``10 u^3 - 15 u^4 + 6 u^5`` of ``u`` clipped to [0, 1].

    It rises from 0 to 1 with zero velocity and acceleration at both ends.
    """
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
