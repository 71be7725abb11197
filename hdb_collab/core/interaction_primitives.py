"""Interaction Primitives (Ben Amor et al., ICRA 2014), the baseline of DESIGN.md 5.

Every demonstration becomes one parameter vector: the DMP weights, goal and start of each human
and robot dimension. A Gaussian over these vectors is the model. While the person moves, open-end
DTW of the observed human positions against the mean human demonstration estimates how much of the
movement has been executed (the phase, hence the duration); the observed positions are linear in
the human parameters at their phases (a DMP is a linear system), so the Gaussian is conditioned on
them in closed form, and the robot's DMP is rolled out with the conditioned parameters from the
current phase and the robot's current state to the end.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg

from hdb_collab.core.database import Scaler
from hdb_collab.core.demonstrations import (
    Demonstration,
    DemonstrationError,
    check_consistent,
    checked_distance,
    checked_state,
)
from hdb_collab.core.dmp import DMP, DMPConfig
from hdb_collab.core.methods import Prediction
from hdb_collab.core.trajectory import at_phase


@dataclass(frozen=True)
class IPConfig:
    """Basis, prior, observation noise and phase estimation of the Interaction Primitives.

    ``ridge`` adds that fraction of each parameter's variance to the diagonal of the covariance
    (scale-free shrinkage: weights and goals have different units); ``observation_noise`` is the
    std of an observed human position as a fraction of the training positions' std.
    ``duration_margin`` widens the demonstrated durations that bound the DTW time scale. The
    defaults were chosen by LOOCV on the ten default LASA pairs (docs/EVALUATION.md, "Hyper-parameters").
    """

    n_basis: int = 20
    ridge: float = 1.0
    observation_noise: float = 1.0
    duration_margin: float = 0.2
    dtw_points: int = 200  # samples of the mean human demonstration the observation is warped onto
    phase_grid: int = 1000  # resolution of the phase at which DMP responses are tabulated

    def __post_init__(self) -> None:
        if self.n_basis < 1:
            raise ValueError(f"n_basis must be at least 1, got {self.n_basis}")
        if not (np.isfinite(self.ridge) and self.ridge >= 0):
            raise ValueError(f"ridge must be finite and non-negative, got {self.ridge}")
        if not (np.isfinite(self.observation_noise) and self.observation_noise > 0):
            raise ValueError(f"observation_noise must be positive, got {self.observation_noise}")
        if not 0 <= self.duration_margin < 1:
            raise ValueError(f"duration_margin must be in [0, 1), got {self.duration_margin}")
        if self.dtw_points < 2 or self.phase_grid < 2:
            raise ValueError(f"dtw_points and phase_grid must be at least 2, got {self.dtw_points}, {self.phase_grid}")


def position_responses(config: DMPConfig, n: int) -> np.ndarray:
    """Response ``(n, n_basis + 2)`` of a DMP's position at phases ``linspace(0, 1, n)`` to its parameters.

    Columns: each weight, the goal, the start (starting at rest). Exact because the transformation
    system is linear and, in phase, independent of the duration: one rollout with unit weights.
    """
    k = config.n_basis
    unit = DMP(config, weights=np.hstack([np.eye(k), np.zeros((k, 2))]), goal=np.zeros(k + 2), tau=1.0)
    goal = np.zeros(k + 2)
    goal[k] = 1.0
    start = np.zeros(k + 2)
    start[k + 1] = 1.0
    return unit.rollout(start, 1.0 / (n - 1), goal=goal).positions[:n]


def sample_stride(mean_duration: float, period: float, dtw_points: int) -> int:
    """Every how many samples the observation is read: about one per DTW reference point."""
    return max(1, int(round(mean_duration / (dtw_points - 1) / period)))


def _spread_per_dimension(variance: np.ndarray, mean: np.ndarray, dimensions: int) -> np.ndarray:
    """The scale of every parameter ``(p,)`` from its own dimension's ``[w, g, y0]`` block: the
    block's mean variance, or where it varies in nothing (one demonstration, identical ones, a joint
    that never moves) its parameters' mean square, or 1 (a floor of 1e-300 gave a precision of
    1e309, inf, and NaN answers).

    One number for all parameters made the jitter, and with it the answers, depend on units: a
    robot in degrees instead of radians moved the LASA paths by up to 5 % of their span, through
    the start positions, which every reversed LASA demonstration shares (variance 0).
    """
    by_dimension = variance.reshape(dimensions, -1).mean(axis=1)
    squares = (mean**2).reshape(dimensions, -1).mean(axis=1)
    spread = np.where(by_dimension > 0, by_dimension, np.where(squares > 0, squares, 1.0))
    return np.repeat(spread, variance.shape[0] // dimensions)


def dtw_costs(observed: np.ndarray, reference: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Open-end DTW: cost ``(M,)`` of warping all of ``observed (k, d)`` onto each prefix of ``reference (M, d)``.

    Sample i may only match reference indices ``low[i] ..= high[i]`` (the time scale bounded to the
    demonstrated durations); ``inf`` marks prefixes no allowed warp ends on. Steps (1, 0), (0, 1),
    (1, 1); each row is one vectorised pass, the horizontal step being a running minimum:
    ``D[j] = C[j] + min_{l <= j} (m[l] - C[l - 1])``.
    """
    m = reference.shape[0]
    columns = np.arange(m)
    previous = None
    for i in range(observed.shape[0]):
        cost = np.sum((reference - observed[i]) ** 2, axis=1)
        cost[(columns < low[i]) | (columns > high[i])] = np.inf
        if previous is None:
            entry = np.full(m, np.inf)
            entry[0] = 0.0
        else:
            entry = np.minimum(previous, np.concatenate([[np.inf], previous[:-1]]))
        entry[~np.isfinite(cost)] = np.inf  # a path enters the row inside the band only
        cumulative = np.cumsum(np.where(np.isfinite(cost), cost, 0.0))
        shifted = np.concatenate([[0.0], cumulative[:-1]])
        row = cumulative + np.minimum.accumulate(entry - shifted)
        row[~np.isfinite(cost)] = np.inf
        previous = row
    return previous


class InteractionPrimitives:
    """The IP baseline behind the method interface: fit, reset, observe, predict."""

    name = "ip"

    def __init__(self, config: IPConfig | None = None) -> None:
        self.config = config or IPConfig()
        self.dmp_config = DMPConfig(n_basis=self.config.n_basis)
        self._observed: list[np.ndarray] = []

    def fit(self, demos: Sequence[Demonstration]) -> InteractionPrimitives:
        check_consistent(demos)
        for demo in demos:
            if len(demo) < 3:
                raise DemonstrationError(
                    f"demonstration {demo.name!r}: IP fits a DMP to it, which needs 3 samples, got {len(demo)}"
                )
        cfg = self.config
        self.period = demos[0].period
        self.d_h, self.d_r = len(demos[0].human_axes), len(demos[0].joint_names)
        durations = np.array([demo.duration for demo in demos])
        self.duration_bounds = (
            durations.min() * (1 - cfg.duration_margin),
            durations.max() * (1 + cfg.duration_margin),
        )
        self.mean_duration = float(durations.mean())

        parameters = np.array([self._parameters(demo) for demo in demos])  # (n, p)
        self.mean = parameters.mean(axis=0)
        centred = parameters - self.mean
        covariance = centred.T @ centred / max(len(demos) - 1, 1)
        variance = np.diag(covariance)
        jitter = 1e-9 * _spread_per_dimension(variance, self.mean, self.d_h + self.d_r)
        regularised = covariance + np.diag(cfg.ridge * variance + jitter)
        # Inverted as a correlation matrix: the parameters' scales span many orders of magnitude (a
        # still start position's jitter against a weight's variance), which a plain inverse loses.
        scale = np.sqrt(np.diag(regularised))
        correlation = regularised / np.outer(scale, scale)
        factor = np.linalg.cholesky(correlation)
        precision = np.linalg.inv(correlation) / np.outer(scale, scale)
        self.precision = (precision + precision.T) / 2  # exactly symmetric, for the Cholesky factors
        self.log_det_precision = -2.0 * float(np.sum(np.log(np.diag(factor))) + np.sum(np.log(scale)))
        self.responses = position_responses(self.dmp_config, cfg.phase_grid)

        human = np.concatenate([d.human_positions for d in demos])
        # A dimension the person never moves keeps raw units, as in the database's scaler: a std of 0 (or
        # rounding noise) floored at 1e-12 made the observation noise so small that the conditioning failed.
        self.human_scale = Scaler.fit(human).scale
        phase = np.linspace(0.0, 1.0, cfg.dtw_points)
        self.reference = np.mean([at_phase(d.human_positions, phase) for d in demos], axis=0) / self.human_scale
        self.stride = sample_stride(self.mean_duration, self.period, cfg.dtw_points)
        self.reset()
        return self

    def _parameters(self, demo: Demonstration) -> np.ndarray:
        """``[w, g, y0]`` of every human then every robot dimension, flattened dimension-major."""
        blocks = []
        for positions in (demo.human_positions, demo.robot_positions):
            dmp = DMP.fit(positions, demo.period, self.dmp_config)
            blocks.append(np.vstack([dmp.weights, dmp.goal, positions[0]]).T.ravel())
        return np.concatenate(blocks)

    def reset(self) -> None:
        self._observed = []

    def _check_fitted(self) -> None:
        if not hasattr(self, "precision"):
            raise RuntimeError("the method is not fitted: call fit(demos)")

    def observe(self, human_state: np.ndarray) -> None:
        self._check_fitted()
        position = checked_state(human_state, 2 * self.d_h, "human state")[0::2]
        checked_distance(position / self.human_scale, "human state")
        self._observed.append(position)

    def phase(self) -> tuple[float, float]:
        """Estimated ``(phase now, duration)``: open-end DTW against the mean human demonstration.

        Each observed sample may only match phases its time allows for a duration within the
        demonstrated ones (widened by ``duration_margin``): unbounded, a tiny observation would
        match anywhere near the start and give an absurd phase.
        """
        if not self._observed:
            raise RuntimeError("no human state observed yet")
        k = len(self._observed)
        if k == 1:
            return 0.0, self.mean_duration
        now = (k - 1) * self.period
        index = self._subsampled(k)
        times = index * self.period
        shortest, longest = self.duration_bounds
        last = self.config.dtw_points - 1
        low = np.minimum(np.ceil(times / longest * last), last)
        high = np.maximum(np.minimum(np.floor(times / shortest * last), last), low)
        # A warp steps at most one reference point from one sample to the next: where the reference
        # is denser than the samples read (short demonstrations), a sample's band reaches on to the
        # next one's, or no warp exists and the phase is undefined.
        high[:-1] = np.maximum(high[:-1], low[1:] - 1)
        costs = dtw_costs(np.array(self._observed)[index] / self.human_scale, self.reference, low, high)
        phase = int(np.argmin(costs)) / last
        return phase, float(np.clip(now / phase, shortest, longest))

    def condition(self, duration: float) -> np.ndarray:
        """Posterior mean parameters given the observed human positions at their phases."""
        information, vector, _, _, _ = self._information(duration, self.stride)
        return np.linalg.solve(information, vector)

    def log_likelihood(self, duration: float, stride: int | None = None, noise: np.ndarray | None = None) -> float:
        """Log marginal likelihood of the observed (subsampled) human positions at their phases.

        ``y ~ N(Phi mu, Phi Sigma Phi^T + W^-1)``, computed in information form from the factor of
        ``Lambda + Phi^T W Phi`` (``Lambda = Sigma^-1``): by the determinant lemma its log-determinant
        less ``log|Lambda| + log|W|`` is that of the covariance, and the quadratic form equals the
        posterior mean ``m``'s ``(y - Phi m)^T W (y - Phi m) + (m - mu)^T Lambda (m - mu)``.
        ``stride`` (default the model's own) lets several models score the same samples, and
        ``noise`` (the std per human dimension; default the model's own) with the same noise.
        """
        information, vector, rows, observed, weights = self._information(duration, stride or self.stride, noise)
        factor = scipy.linalg.cho_factor(information)
        theta = scipy.linalg.cho_solve(factor, vector)
        q = self.config.n_basis + 2
        residual = observed - rows @ theta[: self.d_h * q].reshape(self.d_h, q).T  # (n_obs, d_h)
        shift = theta - self.mean
        quadratic = float(np.sum(weights * residual**2) + shift @ self.precision @ shift)
        n = observed.shape[0]
        log_det = 2.0 * np.sum(np.log(np.diag(factor[0]))) - self.log_det_precision - n * np.sum(np.log(weights))
        return -0.5 * (quadratic + log_det + observed.size * np.log(2.0 * np.pi))

    def _information(
        self, duration: float, stride: int, noise: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Posterior information matrix and vector, with the responses, positions and noise precisions.

        Positions are linear in a dimension's ``[w, g, y0]`` at a phase, so the observations add
        ``rows^T rows / noise^2`` to that dimension's block of the information matrix.
        """
        cfg = self.config
        index = self._subsampled(len(self._observed), stride)
        rows = self._response_at(np.clip(index * self.period / duration, 0.0, 1.0))  # (n_obs, q)
        observed = np.array(self._observed)[index]  # (n_obs, d_h)
        weights = 1.0 / (cfg.observation_noise * self.human_scale if noise is None else noise) ** 2  # (d_h,)
        q = cfg.n_basis + 2
        information = self.precision.copy()
        vector = self.precision @ self.mean
        gram = rows.T @ rows
        for dim in range(self.d_h):
            block = slice(dim * q, (dim + 1) * q)
            information[block, block] += weights[dim] * gram
            vector[block] += weights[dim] * rows.T @ observed[:, dim]
        return information, vector, rows, observed, weights

    def _subsampled(self, k: int, stride: int | None = None) -> np.ndarray:
        """Indices of the observed samples used: every ``stride``-th from the first, and the last."""
        return np.unique(np.append(np.arange(0, k, stride or self.stride), k - 1))

    def _response_at(self, s: np.ndarray) -> np.ndarray:
        grid = np.linspace(0.0, 1.0, self.config.phase_grid)
        return np.stack([np.interp(s, grid, column) for column in self.responses.T], axis=1)

    def robot_dmp(self, theta: np.ndarray, duration: float) -> DMP:
        """The robot's DMP of parameter vector ``theta`` lasting ``duration``."""
        q = self.config.n_basis + 2
        robot = theta[self.d_h * q :].reshape(self.d_r, q)
        return DMP(self.dmp_config, weights=robot[:, :-2].T, goal=robot[:, -2], tau=duration)

    def predict(self, robot_state: np.ndarray) -> Prediction:
        self._check_fitted()
        return self.answer(robot_state, *self.phase())

    def answer(self, robot_state: np.ndarray, phase: float, duration: float) -> Prediction:
        """The prediction at a phase estimate already made (``phase()``): the mixture reuses its own."""
        robot_state = checked_state(robot_state, 2 * self.d_r, "robot state")
        theta = self.condition(duration)
        trajectory = self.robot_dmp(theta, duration).rollout(
            robot_state[0::2], self.period, start_velocity=robot_state[1::2], start_time=phase * duration
        )
        human = theta[: self.d_h * (self.config.n_basis + 2)].reshape(self.d_h, -1)
        return Prediction(
            robot_path=trajectory.as_path(),
            human_path=self._response_at(np.linspace(phase, 1.0, 50)) @ human.T,
            info={"phase": phase, "duration": duration},
        )


SELECTION_NOISE = 0.1  # the mixture's task-scoring noise, a fraction of the pooled human std (docs/HDB_TRACK.md)


class IPMixture:
    """IP's multi-task form (Ewerton et al., Humanoids 2015): one IP per task, chosen by likelihood.

    One Gaussian cannot hold diverse movements, so the demonstrations are grouped by ``task``
    and each group gets its own IP. Every human state goes to all of them; at ``predict`` each
    scores the observed positions by their marginal likelihood at its own phase estimate, all on
    the same samples (one stride from the pooled mean duration: a count that differed per task
    would bias the comparison) and with the same observation noise, ``selection_noise`` times the
    std of all tasks' human positions (each IP's own noise is a fraction of *its* task's spread:
    scored with it, the task of the smallest spread explains every observation near the common
    start best). With a uniform prior the task posterior is the softmax of these; the answer is
    the most probable task's IP's own prediction.
    """

    name = "ip_mixture"

    def __init__(self, config: IPConfig | None = None, selection_noise: float = SELECTION_NOISE) -> None:
        if not (np.isfinite(selection_noise) and selection_noise > 0):
            raise ValueError(f"selection_noise must be positive, got {selection_noise}")
        self.config = config or IPConfig()
        self.selection_noise = float(selection_noise)
        self.primitives: tuple[InteractionPrimitives, ...] = ()

    def fit(self, demos: Sequence[Demonstration]) -> IPMixture:
        check_consistent(demos)
        groups: dict[str, list[Demonstration]] = {}
        for demo in demos:
            groups.setdefault(demo.task, []).append(demo)
        for task, group in groups.items():
            if len(group) < 2:
                raise DemonstrationError(
                    f"task {task!r} has {len(group)} demonstration(s); its IP needs at least 2 for a covariance"
                )
        self.tasks = tuple(groups)
        self.primitives = tuple(InteractionPrimitives(self.config).fit(group) for group in groups.values())
        mean_duration = float(np.mean([demo.duration for demo in demos]))
        self.stride = sample_stride(mean_duration, demos[0].period, self.config.dtw_points)
        self.noise = self.selection_noise * Scaler.fit(np.concatenate([demo.human_positions for demo in demos])).scale
        return self

    def _check_fitted(self) -> None:
        if not self.primitives:
            raise RuntimeError("the method is not fitted: call fit(demos)")

    def reset(self) -> None:
        for primitive in self.primitives:
            primitive.reset()

    def observe(self, human_state: np.ndarray) -> None:
        self._check_fitted()
        for primitive in self.primitives:
            primitive.observe(human_state)

    def predict(self, robot_state: np.ndarray) -> Prediction:
        self._check_fitted()
        estimates = [primitive.phase() for primitive in self.primitives]
        log_likelihood = np.array(
            [
                primitive.log_likelihood(duration, self.stride, self.noise)
                for primitive, (_, duration) in zip(self.primitives, estimates, strict=True)
            ]
        )
        posterior = np.exp(log_likelihood - log_likelihood.max())
        posterior /= posterior.sum()
        best = int(np.argmax(log_likelihood))
        prediction = self.primitives[best].answer(robot_state, *estimates[best])
        return replace(
            prediction,
            task=self.tasks[best],
            task_confidence=float(posterior[best]),
            info={**prediction.info, "task_log_likelihoods": log_likelihood.tolist()},
        )
