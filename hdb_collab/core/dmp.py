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

import threading
from collections import OrderedDict
from dataclasses import dataclass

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
        if not (
            0 < self.alpha_z < np.inf
            and 0 < self.final_phase < 1
            and 0 < self.width < np.inf
            and 0 <= self.ridge < np.inf
        ):
            raise ValueError(f"invalid DMP configuration {self}")

    @property
    def beta_z(self) -> float:
        return self.alpha_z / 4.0

    @property
    def alpha_x(self) -> float:
        return -float(np.log(self.final_phase))


_BAND = 8.0  # Gaussians are evaluated within this many standard deviations (exp(-32) beyond)


def _banded_basis(config: DMPConfig, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Basis values ``(2 r + 1, len(s))`` of the Gaussians near each time, their columns in a
    basis padded by ``r`` on either side, and ``r``.

    Only the Gaussians within ``_BAND`` standard deviations of each time are evaluated: the
    others are below ``exp(-32)`` of the peak, and skipping them makes the basis cheap. The
    times run along the rows, so every elementwise step is one long loop.
    """
    s = np.asarray(s, dtype=float)
    n = config.n_basis
    reach = min(n, int(np.ceil(_BAND * config.width)))
    offsets = np.arange(-reach, reach + 1)[:, None]
    u = s * max(n - 1, 1)  # times in spacings between centres
    nearest = np.rint(u).clip(0, n - 1)
    psi = (u - nearest) - offsets  # distances to the nearby centres, in spacings
    psi *= psi
    psi *= -0.5 / config.width**2
    np.exp(psi, out=psi)
    columns = offsets + nearest.astype(np.int64)  # distinct within a time
    psi *= (columns >= 0) & (columns < n)
    psi *= np.exp(-config.alpha_x * s) / np.maximum(psi.sum(axis=0), 1e-300)
    return psi, columns + reach, reach


def basis(config: DMPConfig, s: np.ndarray) -> np.ndarray:
    """Normalised, phase-scaled basis ``(len(s), n_basis)`` at normalised times ``s = t / tau``."""
    values, columns, reach = _banded_basis(config, s)
    width = config.n_basis + 2 * reach
    padded = np.zeros((values.shape[1], width))
    # One flat scatter (a time's columns are distinct); put_along_axis is several times slower.
    padded.ravel()[columns + np.arange(values.shape[1]) * width] = values
    return padded[:, reach : reach + config.n_basis]


def _derivative(y: np.ndarray, period: float) -> np.ndarray:
    """``np.gradient(y, period, axis=0)`` (central inside, one-sided at the ends), without its
    argument handling: for a path of a few hundred samples that was most of its cost."""
    out = np.empty_like(y)
    np.subtract(y[2:], y[:-2], out=out[1:-1])
    out[1:-1] /= 2.0 * period
    out[0] = (y[1] - y[0]) / period
    out[-1] = (y[-1] - y[-2]) / period
    return out


@dataclass(frozen=True, eq=False)
class _SampleGrid:
    """The basis of a movement of ``steps`` periods, at its samples and at its steps' midpoints.

    A DMP fitted on a path sampled every ``period`` and rolled out over the whole movement at the
    same period (what ``synthesise`` does) needs the basis at exactly these times twice: for the
    regression and for the rollout's forcing term. It is evaluated once, for both.
    """

    rollout: np.ndarray  # (2 steps + 1, n_basis): the midpoints, then the samples
    gram: np.ndarray  # (n_basis, n_basis): phi.T phi + ridge I; the weights solve gram w = phi.T target

    @property
    def phi(self) -> np.ndarray:
        """The basis at the samples ``(steps + 1, n_basis)``: the rollout's last rows (a view, no copy)."""
        return self.rollout[self.rollout.shape[0] // 2 :]


# What the grids kept for reuse may hold: 64 grids of a few hundred steps (LASA lengths, 0.5 MB each)
# fit in it, while a cache counted in grids held 64 x 4.8 MB at 10 000-step paths.
GRID_CACHE_BYTES = 64 * 2**20

_grids: OrderedDict[tuple[DMPConfig, int], _SampleGrid] = OrderedDict()
_grids_lock = threading.Lock()  # the recogniser's and synthesiser's worker threads share the cache
_grid_bytes = 0


def _grid(config: DMPConfig, steps: int) -> _SampleGrid:
    """The regression and rollout matrices of a movement of ``steps`` periods (cached by length, the
    least recently used dropped beyond ``GRID_CACHE_BYTES``; a grid larger than that is not kept).

    Solving for the weights of each fit (``n_basis`` squared, a few right-hand sides) rather than
    for the solution operator once (``steps + 1`` right-hand sides) makes a length not seen before
    cheap: a method whose paths vary in length (``hdb_track``) rarely hits this cache.
    """
    global _grid_bytes
    key = (config, steps)
    with _grids_lock:
        grid = _grids.get(key)
        if grid is not None:
            _grids.move_to_end(key)
            return grid
    k = np.arange(steps + 1)
    rollout = basis(config, np.concatenate([(k[:-1] + 0.5) / steps, k / steps]))
    phi = rollout[steps:]
    gram = phi.T @ phi + config.ridge * np.eye(config.n_basis)
    for array in (rollout, gram):
        array.setflags(write=False)
    grid = _SampleGrid(rollout=rollout, gram=gram)
    size = rollout.nbytes + gram.nbytes
    with _grids_lock:
        if key not in _grids and size <= GRID_CACHE_BYTES:
            _grids[key] = grid
            _grid_bytes += size
            while _grid_bytes > GRID_CACHE_BYTES:
                _, dropped = _grids.popitem(last=False)
                _grid_bytes -= dropped.rollout.nbytes + dropped.gram.nbytes
    return grid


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
        dy = _derivative(y, period)
        ddy = _derivative(dy, period)
        goal = y[-1]
        target = tau**2 * ddy - config.alpha_z * (config.beta_z * (goal - y) - tau * dy)
        grid = _grid(config, y.shape[0] - 1)
        weights = np.linalg.solve(grid.gram, (target.T @ grid.phi).T)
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

        # Forcing at each step's midpoint (the held input) and at the samples (for accelerations);
        # over the whole movement at the fitting period, the basis is the fit's own.
        if start_time == 0.0 and abs(steps * h - tau) <= 1e-9 * tau:
            forcing = _grid(cfg, steps).rollout @ self.weights
        else:
            midpoints = start_time + (k[:-1] + 0.5) * h
            forcing = self.forcing(np.concatenate([midpoints / tau, (start_time + times) / tau]))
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
