"""HDB tracking: recognition over the whole observation, answers within the demonstrations' range.

The paper's HDB recognises from a window of four samples and answers with node means. Here every
sample of the database (it knows its demonstration and index) is a state of a left-to-right hidden
Markov model: each observed human state advances a forward recursion over all of them, so the
belief of *which demonstrations are consistent, and where in each the person is,* sharpens as the
movement goes on, at a cost per update that does not depend on how much has been observed.

The answer blends the tracked demonstrations' robot remainders (aligned at their recognised
phases, timed by the person's pace) and conditions the blend on the robot's current position, as a
Gaussian over the demonstrations, so it starts where the robot is and carries the deviations
that the demonstrations show persisting to the end.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hdb_collab.core.database import DatabaseConfig, HierarchicalDatabase
from hdb_collab.core.demonstrations import Demonstration
from hdb_collab.core.methods import Prediction
from hdb_collab.core.trajectory import TimedPath


@dataclass(frozen=True)
class TrackingConfig:
    """Alignment model, demonstration weights, pace and conditioning (chosen by LOOCV; README)."""

    emission_scale: float = 0.3  # std of an observed human state around a sample's, standardised units
    step_log_probs: tuple[float, float, float] = (-1.0, 0.0, -1.0)  # stay, advance one sample, skip one
    start_spread: float = 0.05  # prior: the observation starts within this fraction of a demonstration
    sharpness: float = 3.0  # demo weights ~ exp(sharpness * mean log-likelihood per observed sample)
    pace_prior: float = 20.0  # samples of prior belief in the demonstrated pace
    pace_bounds: tuple[float, float] = (0.5, 2.0)  # the person's pace relative to a demonstration
    path_points: int = 100
    condition_noise: float = 0.005  # robot position noise, as a fraction of the robot positions' variance
    condition_ridge: float = 0.1  # shrinkage of the demonstrations' position covariance
    phase_uncertainty: float = 0.1  # along-path noise: this fraction of the remaining duration at robot speed
    use_human: bool = True  # False: the ablation, the elapsed time alone drives the alignment

    def __post_init__(self) -> None:
        if not self.emission_scale > 0:
            raise ValueError(f"emission_scale must be positive, got {self.emission_scale}")
        if len(self.step_log_probs) != 3 or not np.all(np.isfinite(self.step_log_probs)):
            raise ValueError(f"step_log_probs must be three finite log-probabilities, got {self.step_log_probs}")
        low, high = self.pace_bounds
        if not 0 < low <= 1 <= high:
            raise ValueError(f"pace_bounds must satisfy 0 < low <= 1 <= high, got {self.pace_bounds}")
        if self.start_spread <= 0 or self.sharpness < 0 or self.pace_prior < 0 or self.path_points < 2:
            raise ValueError(f"invalid tracking configuration {self}")
        if self.condition_noise <= 0 or self.condition_ridge < 0 or self.phase_uncertainty < 0:
            raise ValueError(f"invalid conditioning parameters in {self}")


class DemonstrationTracker:
    """Forward recursion of the alignment HMM over every database sample ``(demo, index)``."""

    def __init__(self, db: HierarchicalDatabase, config: TrackingConfig) -> None:
        self.db, self.config = db, config
        self.states = db.scaler.transform(db.human)  # (N, d_h)
        self.demo = db.demo_of_sample()
        self.lengths = np.diff(db.offsets)
        self.index = np.arange(db.n_samples) - db.offsets[self.demo]
        self.log_prior = -self.index / (config.start_spread * self.lengths[self.demo])
        stay, advance, skip = config.step_log_probs
        self._steps = ((0, stay), (1, advance), (2, skip))
        self.reset()

    def reset(self) -> None:
        self.log_belief: np.ndarray | None = None
        self.observed = 0

    def observe(self, human_state: np.ndarray) -> None:
        """One forward step: predict along the demonstrations, weigh by the new observation."""
        if self.config.use_human:
            z = self.db.scaler.transform(human_state)
            log_emission = -0.5 * np.sum((self.states - z) ** 2, axis=1) / self.config.emission_scale**2
        else:
            log_emission = 0.0
        if self.log_belief is None:
            belief = self.log_prior + log_emission
        else:
            belief = np.full(self.db.n_samples, -np.inf)
            for shift, log_p in self._steps:
                moved = np.full(self.db.n_samples, -np.inf)
                moved[shift:] = self.log_belief[: self.db.n_samples - shift] + log_p
                moved[self.index < shift] = -np.inf  # no step across a demonstration's start
                belief = np.logaddexp(belief, moved)
            belief = belief + log_emission
        self.log_belief = belief - belief.max()
        self.observed += 1

    def demonstration_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """Per demonstration: log-likelihood of the observation ``(D,)``, most probable index ``(D,)``."""
        if self.log_belief is None:
            raise RuntimeError("no human state observed yet")
        starts = self.db.offsets[:-1]
        log_likelihood = np.logaddexp.reduceat(self.log_belief, starts)
        best = np.maximum.reduceat(self.log_belief, starts)
        hits = np.flatnonzero(self.log_belief == best[self.demo])
        first_hit = hits[np.unique(self.demo[hits], return_index=True)[1]]
        return log_likelihood, self.index[first_hit]


class HDBTrackMethod:
    """HDB with demonstration tracking: whole-observation recognition and blended, conditioned answers."""

    name = "hdb_track"

    def __init__(self, tracking: TrackingConfig | None = None, database: DatabaseConfig | None = None) -> None:
        self.config = tracking or TrackingConfig()
        self.database_config = database or DatabaseConfig()
        self._tracker: DemonstrationTracker | None = None

    def fit(self, demos: Sequence[Demonstration]) -> HDBTrackMethod:
        return self.use(HierarchicalDatabase(self.database_config).fit(demos))

    def use(self, db: HierarchicalDatabase) -> HDBTrackMethod:
        """Track the demonstrations stored in an already built database."""
        self.db = db
        self._tracker = DemonstrationTracker(db, self.config)
        positions = db.robot[:, 0::2]
        self._robot_positions = positions
        self._noise = self.config.condition_noise * float(positions.var(axis=0).mean())
        return self

    @property
    def tracker(self) -> DemonstrationTracker:
        if self._tracker is None:
            raise RuntimeError("the method is not fitted: call fit(demos) or use(database)")
        return self._tracker

    def reset(self) -> None:
        self.tracker.reset()

    def observe(self, human_state: np.ndarray) -> None:
        self.tracker.observe(np.asarray(human_state, dtype=float))

    def predict(self, robot_state: np.ndarray) -> Prediction:
        cfg, tracker = self.config, self.tracker
        log_likelihood, index = tracker.demonstration_estimates()
        n = max(tracker.observed, 1)
        weights = np.exp(cfg.sharpness * (log_likelihood - log_likelihood.max()) / n)
        weights /= weights.sum()

        remainders = self._remainders(index)  # (D, M, d_r)
        low, high = cfg.pace_bounds
        pace = np.clip((index + 1 + cfg.pace_prior) / (n + cfg.pace_prior), low, high)
        durations = (tracker.lengths - 1 - index) * self.db.period / pace
        duration = max(float(weights @ durations), 2 * self.db.period)
        blend = np.tensordot(weights, remainders, axes=1)  # (M, d_r)

        current = np.asarray(robot_state, dtype=float)[0::2]
        along = np.asarray(robot_state, dtype=float)[1::2] * cfg.phase_uncertainty * duration
        blend = self._conditioned(remainders, blend, current, along)
        times = np.linspace(0.0, duration, cfg.path_points)
        return Prediction(
            robot_path=TimedPath(times, blend, duration),
            info={"weights": weights.tolist(), "indices": index.tolist(), "duration": duration},
        )

    def _remainders(self, index: np.ndarray) -> np.ndarray:
        """Each demonstration's robot positions from ``index`` to its end at ``path_points`` even steps."""
        u = np.linspace(0.0, 1.0, self.config.path_points)
        last = self.tracker.lengths - 1
        fractional = index[:, None] + u[None, :] * (last - index)[:, None]
        low = np.minimum(np.floor(fractional).astype(np.int64), last[:, None])
        high = np.minimum(low + 1, last[:, None])
        frac = (fractional - low)[..., None]
        start = self.db.offsets[:-1, None]
        return self._robot_positions[start + low] * (1 - frac) + self._robot_positions[start + high] * frac

    def _conditioned(
        self, remainders: np.ndarray, blend: np.ndarray, current: np.ndarray, along: np.ndarray
    ) -> np.ndarray:
        """The blend given that its first point is observed at ``current`` (Gaussian over the demos).

        The demos' remainders are samples of the prior; the observation noise is a floor plus a
        term along the robot's velocity, for the uncertainty of the phase at which it is compared.
        """
        d = remainders.shape[0]
        starts = remainders[:, 0, :]
        flat = remainders.reshape(d, -1)
        start_dev = starts - starts.mean(axis=0)
        flat_dev = flat - flat.mean(axis=0)
        c_ss = start_dev.T @ start_dev / d
        dims = c_ss.shape[0]
        c_ss = c_ss + (self.config.condition_ridge * np.trace(c_ss) / dims + self._noise) * np.eye(dims)
        c_ss = c_ss + np.outer(along, along)
        c_fs = flat_dev.T @ start_dev / d
        correction = c_fs @ np.linalg.solve(c_ss, current - blend[0])
        return blend + correction.reshape(blend.shape)
