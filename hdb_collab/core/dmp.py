"""Discrete dynamic movement primitives (Ijspeert et al. 2013), one per dimension, shared phase.

``tau dz = alpha_z (beta_z (g - y) - z) + f(x)``, ``tau dy = z``, ``tau dx = -alpha_x x``, with
``beta_z = alpha_z / 4`` (critical damping) and ``x(tau) = final_phase``. The forcing term is
``f(x) = x * sum_i psi_i w_i / sum_i psi_i`` with Gaussians placed evenly in time, *not* scaled by
``g - y_0``: the start is moved to the robot's current joints, and the scaled form distorts the
shape or breaks when the start is close to the goal.

The rollout is exact for a forcing term held constant over each output step (evaluated at the
step's midpoint): the transformation system is linear, so its response is a closed-form
homogeneous part plus a second-order recursive filter of the input. No Python loop runs over
time steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import lfilter

from hdb_collab.core.trajectory import Trajectory


@dataclass(frozen=True)
class DMPConfig:
    """Basis functions, gains and regression ridge shared by every DMP of a method."""

    n_basis: int = 30
    alpha_z: float = 25.0
    final_phase: float = 0.01
    width: float = 0.5  # Gaussian std as a fraction of the spacing between centres
    ridge: float = 1e-6

    def __post_init__(self) -> None:
        if self.n_basis < 1:
            raise ValueError(f"n_basis must be at least 1, got {self.n_basis}")
        if self.alpha_z <= 0 or not 0 < self.final_phase < 1 or self.width <= 0 or self.ridge < 0:
            raise ValueError(f"invalid DMP configuration {self}")

    @property
    def beta_z(self) -> float:
        return self.alpha_z / 4.0

    @property
    def alpha_x(self) -> float:
        return -float(np.log(self.final_phase))


_BAND = 8.0  # Gaussians are evaluated within this many standard deviations (exp(-32) beyond)


def _banded_basis(config: DMPConfig, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Basis values ``(len(s), 2 r + 1)`` of the Gaussians near each time, their columns in a
    basis padded by ``r`` on either side, and ``r``.

    Only the Gaussians within ``_BAND`` standard deviations of each time are evaluated: the
    others are below ``exp(-32)`` of the peak, and skipping them makes the basis cheap.
    """
    s = np.asarray(s, dtype=float)
    n = config.n_basis
    spacing = 1.0 / max(n - 1, 1)
    sigma = config.width * spacing
    reach = min(n, int(np.ceil(_BAND * sigma / spacing)))
    nearest = np.clip(np.rint(s / spacing).astype(np.int64), 0, n - 1)
    columns = nearest[:, None] + np.arange(-reach, reach + 1)[None, :]  # distinct within a row
    inside = (columns >= 0) & (columns < n)
    psi = np.where(inside, np.exp(-0.5 * ((s[:, None] - columns * spacing) / sigma) ** 2), 0.0)
    x = np.exp(-config.alpha_x * s)
    return psi * (x / np.maximum(psi.sum(axis=1), 1e-300))[:, None], columns + reach, reach


def basis(config: DMPConfig, s: np.ndarray) -> np.ndarray:
    """Normalised, phase-scaled basis ``(len(s), n_basis)`` at normalised times ``s = t / tau``."""
    values, columns, reach = _banded_basis(config, s)
    width = config.n_basis + 2 * reach
    padded = np.zeros((values.shape[0], width))
    # One flat scatter (a row's columns are distinct); put_along_axis is several times slower.
    padded.ravel()[(np.arange(values.shape[0]) * width)[:, None] + columns] = values
    return padded[:, reach : reach + config.n_basis]


@lru_cache(maxsize=256)
def _regression(config: DMPConfig, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """``phi.T (n_basis, n_samples)`` and the ridge Gram matrix ``(n_basis, n_basis)`` of a
    demonstration of ``n_samples``: the weights solve ``gram w = phi.T target``.

    Solving for the weights of each fit (``n_basis`` squared, a few right-hand sides) rather than
    for the solution operator once (``n_samples`` right-hand sides) makes a length not seen
    before cheap: a method whose paths vary in length (``hdb_track``) rarely hits this cache.
    """
    phi = basis(config, np.linspace(0.0, 1.0, n_samples))
    phi_t = np.ascontiguousarray(phi.T)
    gram = phi_t @ phi + config.ridge * np.eye(config.n_basis)
    phi_t.setflags(write=False)
    gram.setflags(write=False)
    return phi_t, gram


@dataclass(frozen=True, eq=False)
class DMP:
    """Learned weights ``(n_basis, d)``, goal ``(d,)`` and duration ``tau`` of a movement."""

    config: DMPConfig
    weights: np.ndarray
    goal: np.ndarray
    tau: float

    @classmethod
    def fit(cls, positions: np.ndarray, period: float, config: DMPConfig | None = None) -> DMP:
        """Learn from positions ``(M, d)`` sampled every ``period`` (the goal is the last sample)."""
        config = config or DMPConfig()
        y = np.asarray(positions, dtype=float)
        if y.ndim != 2 or y.shape[0] < 3:
            raise ValueError(f"a DMP needs positions (M >= 3, d), got shape {y.shape}")
        tau = (y.shape[0] - 1) * period
        dy = np.gradient(y, period, axis=0)
        ddy = np.gradient(dy, period, axis=0)
        goal = y[-1]
        target = tau**2 * ddy - config.alpha_z * (config.beta_z * (goal - y) - tau * dy)
        phi_t, gram = _regression(config, y.shape[0])
        weights = np.linalg.solve(gram, phi_t @ target)
        return cls(config=config, weights=weights, goal=goal.copy(), tau=float(tau))

    def forcing(self, s: np.ndarray) -> np.ndarray:
        """Forcing term ``(len(s), d)`` at normalised times ``s``: the sparse basis, scattered into a
        dense matrix, times the weights (one BLAS product; gathering the weights per band is slower)."""
        return basis(self.config, s) @ self.weights

    def rollout(
        self,
        start: np.ndarray,
        period: float,
        *,
        start_velocity: np.ndarray | None = None,
        start_time: float = 0.0,
        end_time: float | None = None,
        goal: np.ndarray | None = None,
    ) -> Trajectory:
        """Integrate from ``start`` (at ``start_time`` into the movement) to ``end_time`` (default tau).

        Times of the result count from 0 at ``start_time``.
        """
        cfg, tau = self.config, self.tau
        goal = self.goal if goal is None else np.asarray(goal, dtype=float)
        end_time = tau if end_time is None else end_time
        y0 = np.asarray(start, dtype=float)
        z0 = np.zeros_like(y0) if start_velocity is None else tau * np.asarray(start_velocity, dtype=float)
        steps = max(1, int(np.ceil((end_time - start_time) / period - 1e-9)))
        k = np.arange(steps + 1)
        times = k * period
        omega = cfg.alpha_z / (2.0 * tau)
        h = period

        # Zero-order-hold input matrix of the critically damped system (closed form).
        e = np.exp(-omega * h)
        i0 = (1.0 - e) / omega
        i1 = (1.0 - e * (1.0 + omega * h)) / omega**2
        gamma_y, gamma_z = i1 / tau**2, i0 / tau - omega * i1 / tau
        n_gamma_y = omega * gamma_y + gamma_z / tau
        n_gamma_z = -(omega**2) * tau * gamma_y - omega * gamma_z

        decay = np.exp(-omega * times)[:, None]
        t = times[:, None]
        # Homogeneous response: exp(A t) s0 = e^{-omega t} (s0 + t N s0), N = A + omega I.
        y_hom = decay * (y0 + t * (omega * y0 + z0 / tau))
        z_hom = decay * (z0 + t * (-(omega**2) * tau * y0 - omega * z0))

        # Forcing at each step's midpoint (the held input) and at the samples (for accelerations).
        forcing = self.forcing(np.concatenate([(start_time + (k[:-1] + 0.5) * h) / tau, (start_time + times) / tau]))
        u = cfg.alpha_z * cfg.beta_z * goal + forcing[:steps]  # (steps, d)
        # Forced response: the impulse response p^m (a + b m) of the double pole p is a
        # second-order recursive filter, run in O(steps) by lfilter (one step of delay).
        p = np.exp(-omega * h)
        denominator = [1.0, -2.0 * p, p * p]
        y, z = y_hom.copy(), z_hom.copy()
        for out, (a, b) in ((y, (gamma_y, h * n_gamma_y)), (z, (gamma_z, h * n_gamma_z))):
            out[1:] += lfilter([a, p * (b - a)], denominator, u, axis=0)

        velocities = z / tau
        accelerations = (cfg.alpha_z * (cfg.beta_z * (goal - y) - z) + forcing[steps:]) / tau**2
        return Trajectory(times=times, positions=y, velocities=velocities, accelerations=accelerations)
