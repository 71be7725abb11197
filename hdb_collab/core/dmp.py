"""Discrete dynamic movement primitives (Ijspeert et al. 2013), one per dimension, shared phase.

``tau dz = alpha_z (beta_z (g - y) - z) + f(x)``, ``tau dy = z``, ``tau dx = -alpha_x x``, with
``beta_z = alpha_z / 4`` (critical damping) and ``x(tau) = final_phase``. The forcing term is
``f(x) = x * sum_i psi_i w_i / sum_i psi_i`` with Gaussians placed evenly in time, *not* scaled by
``g - y_0``: the start is moved to the robot's current joints, and the scaled form distorts the
shape or breaks when the start is close to the goal.

The rollout is exact for a forcing term held constant over each output step (evaluated at the
step's midpoint): the transformation system is linear, so its response is a closed-form
homogeneous part plus a discrete convolution. No Python loop runs over time steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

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


def basis(config: DMPConfig, s: np.ndarray) -> np.ndarray:
    """Normalised, phase-scaled basis ``(len(s), n_basis)`` at normalised times ``s = t / tau``."""
    s = np.asarray(s, dtype=float)
    centres = np.linspace(0.0, 1.0, config.n_basis)
    sigma = config.width * (1.0 / max(config.n_basis - 1, 1))
    psi = np.exp(-0.5 * ((s[:, None] - centres[None, :]) / sigma) ** 2)
    x = np.exp(-config.alpha_x * s)
    return psi * (x / np.maximum(psi.sum(axis=1), 1e-300))[:, None]


@lru_cache(maxsize=256)
def _regression(config: DMPConfig, n_samples: int) -> np.ndarray:
    """Ridge solution operator ``(n_basis, n_samples)`` for a demonstration of ``n_samples``."""
    phi = basis(config, np.linspace(0.0, 1.0, n_samples))
    gram = phi.T @ phi + config.ridge * np.eye(config.n_basis)
    operator = np.linalg.solve(gram, phi.T)
    operator.setflags(write=False)
    return operator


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
        weights = _regression(config, y.shape[0]) @ target
        return cls(config=config, weights=weights, goal=goal.copy(), tau=float(tau))

    def forcing(self, s: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Forcing term ``(len(s), d)`` at normalised times ``s``."""
        return basis(self.config, s) @ (self.weights if weights is None else weights)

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

        mid = (start_time + (k[:-1] + 0.5) * h) / tau
        u = cfg.alpha_z * cfg.beta_z * goal + self.forcing(mid)  # (steps, d)
        m = times[:-1]
        impulse_y = np.exp(-omega * m) * (gamma_y + m * n_gamma_y)
        impulse_z = np.exp(-omega * m) * (gamma_z + m * n_gamma_z)
        y, z = y_hom.copy(), z_hom.copy()
        for dim in range(u.shape[1]):
            y[1:, dim] += np.convolve(u[:, dim], impulse_y)[:steps]
            z[1:, dim] += np.convolve(u[:, dim], impulse_z)[:steps]

        f_at = self.forcing((start_time + times) / tau)
        velocities = z / tau
        accelerations = (cfg.alpha_z * (cfg.beta_z * (goal - y) - z) + f_at) / tau**2
        return Trajectory(times=times, positions=y, velocities=velocities, accelerations=accelerations)
