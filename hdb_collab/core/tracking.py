"""HDB tracking: recognition over the whole observation, answers within the demonstrations' range.

The paper's HDB recognises from a window of four samples and answers with node means. Here every
sample of the database (it knows its demonstration and index) is a state of a left-to-right hidden
Markov model: each observed human state advances a forward recursion over all of them, so the
belief of *which demonstrations are consistent, and where in each the person is,* sharpens as the
movement goes on, at a cost per update that does not depend on how much has been observed.

The answer blends the tracked demonstrations' robot remainders (aligned at their recognised
phases, timed at their demonstrated pace, drawn toward the person's as the observation outgrows
``pace_prior`` samples), then conditions the blend, treating the demonstrations as
samples of a Gaussian, first on the human movement observed so far (weakly: what varies with the
person's movement in the demonstrations) together with the person's current position (as strongly
as a leave-one-out over the demonstrations finds it tells the robot's remainder, per phase: where
the hand is going decides a handover's goal), and then on the robot's current position (how
strongly is chosen per phase the same way), so it starts where the robot is and carries the
deviations that the demonstrations show persisting to the end. The answer is a combination of
the demonstrations' remainders whose coefficients sum to one: it lies in their range, but for
what the conditioning extrapolates where the robot is where no demonstration was, and that is
scaled back where it would take the answer more than ``REACH`` of that range outside it. In a database
of several tasks each of the most probable tasks answers so, and the answers are blended by the
task posterior.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hdb_collab.core import cancel
from hdb_collab.core.database import DatabaseConfig, HierarchicalDatabase, constant_columns
from hdb_collab.core.demonstrations import Demonstration, checked_distance, checked_state
from hdb_collab.core.methods import Prediction
from hdb_collab.core.trajectory import TimedPath

_NEGLIGIBLE = 1e-3  # posterior, relative to the best task's, below which a task's answer is not blended
# How far outside its task's demonstrated range of robot positions (per joint, in widths of that
# range) an answer may reach: the conditioning extrapolates linearly, and a robot 1e17 away got an
# answer ending 9e16 away. The LASA answers reach at most 0.08 of the range outside (paper and closed
# loop protocols), which the bound leaves as they are.
REACH = 1.0
# The largest ratio of the robot's along-path variance to its position noise. The conditioning solves
# with their sum, which loses about this ratio times double precision's epsilon: a robot moving at
# 1e8 got an answer that had lost two thirds of what its position across the motion tells, at 1e9 the
# sum was singular (numpy's LinAlgError).
# At this ratio half of the digits are left, and the position along the path is as good as unobserved
# (the answer's limit for a spread without end, to about the same). LASA's ratio is 4e3 at most.
MAX_NOISE_RATIO = 1.0 / math.sqrt(np.finfo(float).eps)


@dataclass(frozen=True)
class TrackingConfig:
    """Alignment model, demonstration weights, pace and conditioning (chosen by LOOCV; docs/HDB_TRACK.md)."""

    emission_scale: float = 1.0  # std of an observed human state around a sample's, standardised units
    step_log_probs: tuple[float, float, float] = (-1.0, 0.0, -1.0)  # stay, advance one sample, skip one
    start_spread: float = 0.05  # prior: the observation starts within this fraction of a demonstration
    sharpness: float = 3.0  # demo weights ~ exp(sharpness * mean log-likelihood per observed sample)
    # Samples of prior belief in the demonstrated pace. Strong: the alignment already follows the
    # person's phase, and extrapolating a pace measured on a few hundred samples rushed the robot in
    # closed loop (LOOCV on the ten default pairs, 20 / 100 / 400 / 1000 / 3000; docs/HDB_TRACK.md).
    pace_prior: float = 1000.0
    pace_bounds: tuple[float, float] = (0.5, 2.0)  # the person's pace relative to a demonstration
    path_points: int = 100
    condition_ridge: float = 0.1  # shrinkage of the demonstrations' covariances (fraction of the diagonal)
    human_noise: float = 0.3  # observed human positions' noise, fraction of their variance
    human_features: int = 10  # observed human positions (evenly over the observation) conditioned on
    # The person's current position is conditioned on too, with its noise (fractions of the human
    # position variance) chosen per phase by leave-one-out over the demonstrations: late in a reach
    # the hand's position tells where the robot must go, early it tells little.
    current_noise_levels: tuple[float, ...] = (1e-4, 3e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1, 0.3, 1.0, 1e3)
    robot_noise_levels: tuple[float, ...] = (0.001, 0.005, 0.02, 0.1, 0.5, 1e3)  # fractions of robot variance
    noise_phases: int = 20  # phases at which the robot noise level is chosen by leave-one-out
    noise_smoothing: int = 1  # neighbouring phases on either side whose leave-one-out errors a choice pools
    # Along-path noise: this fraction of the remaining duration at robot speed (LOOCV on the ten
    # default pairs over 0 / 0.1 / 0.2 / 0.3 / 0.5 by the mean MSE over conditions, both protocols; docs/HDB_TRACK.md).
    phase_uncertainty: float = 0.2
    state_beam: float = 30.0  # nats below its demonstration's best at which an alignment state is dropped
    demo_beam: float = 12.0  # tempered log-weight below its task's best at which a demonstration is dropped
    # log-likelihood below the best task's at which a task is dropped. Off by default: a dropped task
    # never comes back, and early evidence can be wrong by far more than any useful beam (LASA
    # JShape_2:Khamesh demo 5 trails NShape:PShape by over 50 nats at 25 % observed and leads from 50 %).
    task_beam: float = np.inf
    # The answer blends the answers of this many most probable tasks by their posterior (1: the most
    # probable task alone): under doubt between tasks the posterior mean has the least expected
    # squared error (multi-task LOOCV, docs/HDB_TRACK.md), and the count bounds the cost of an update.
    blend_tasks: int = 3
    use_human: bool = True  # False: the ablation, the elapsed time alone drives the alignment

    def __post_init__(self) -> None:
        finite = ("emission_scale", "start_spread", "sharpness", "pace_prior", "condition_ridge", "human_noise")
        finite += ("phase_uncertainty",)
        if bad := [name for name in finite if not np.isfinite(getattr(self, name))]:
            raise ValueError(f"{', '.join(bad)} must be finite, got {self}")
        if not self.emission_scale > 0:
            raise ValueError(f"emission_scale must be positive, got {self.emission_scale}")
        if len(self.step_log_probs) != 3 or not np.all(np.isfinite(self.step_log_probs)):
            raise ValueError(f"step_log_probs must be three finite log-probabilities, got {self.step_log_probs}")
        low, high = self.pace_bounds
        if not 0 < low <= 1 <= high:
            raise ValueError(f"pace_bounds must satisfy 0 < low <= 1 <= high, got {self.pace_bounds}")
        if self.start_spread <= 0 or self.sharpness < 0 or self.pace_prior < 0 or self.path_points < 2:
            raise ValueError(f"invalid tracking configuration {self}")
        if (
            self.condition_ridge < 0
            or self.human_noise <= 0
            or self.human_features < 1
            or self.noise_phases < 2
            or self.noise_smoothing < 0
        ):
            raise ValueError(f"invalid conditioning parameters in {self}")
        levels = (*self.robot_noise_levels, *self.current_noise_levels)
        if (
            not self.robot_noise_levels
            or not self.current_noise_levels
            or not all(0 < level < np.inf for level in levels)
            or self.phase_uncertainty < 0
        ):
            raise ValueError(f"invalid conditioning parameters in {self}")
        if self.blend_tasks < 1:
            raise ValueError(f"blend_tasks must be at least 1, got {self.blend_tasks}")
        if not all(beam > 0 for beam in (self.state_beam, self.demo_beam, self.task_beam)):
            raise ValueError(f"beams must be positive (inf: no pruning), got {self}")


class DemonstrationTracker:
    """Forward recursion of the alignment HMM over the database samples ``(demo, index)``.

    Only the states within ``state_beam`` nats of their demonstration's best are kept, and a
    demonstration is dropped once it can no longer matter (its task improbable, or its tempered
    weight below ``demo_beam`` nats): the cost per update is the number of live states, which
    shrinks as the observation rules demonstrations out, whatever the database size. With infinite
    beams the recursion is exact.
    """

    def __init__(self, db: HierarchicalDatabase, config: TrackingConfig) -> None:
        self.db, self.config = db, config
        self.states = db.scaler.transform(db.human)  # (N, d_h)
        self.demo = db.demo_of_sample()
        self.lengths = np.diff(db.offsets)
        self.index = np.arange(db.n_samples) - db.offsets[self.demo]
        tasks = db.tasks
        self.task_of_demo = np.array([tasks.index(task) for task in db.demo_tasks])
        # Every demonstration is a priori equally likely, its start within ``start_spread`` of it
        # (exponential, cut at three spreads); steps are normalised, so the forward pass gives each
        # demonstration's true likelihood.
        log_prior = -self.index / (config.start_spread * self.lengths[self.demo])
        log_prior[log_prior < -3.0] = -np.inf
        log_prior = log_prior - np.logaddexp.reduceat(log_prior, db.offsets[:-1])[self.demo]
        self._first_states = np.flatnonzero(np.isfinite(log_prior))
        self._first_values = log_prior[self._first_states]
        steps = np.asarray(config.step_log_probs, dtype=float)
        self._steps = tuple(zip((0, 1, 2), steps - np.logaddexp.reduce(steps), strict=True))
        self.reset()

    def reset(self) -> None:
        self.active: np.ndarray | None = None  # live states, sorted
        self.values: np.ndarray | None = None  # their log beliefs (the best is 0)
        self.observed = 0

    def observe(self, human_state: np.ndarray) -> None:
        """One forward step: advance along the demonstrations, weigh by the new observation, prune."""
        cfg = self.config
        human_state = checked_state(human_state, self.states.shape[1], "human state")
        if self.active is None:
            states, values = self._first_states, self._first_values
        else:
            states, values = self._advanced()
        if cfg.use_human:
            z = checked_distance(self.db.scaler.transform(human_state), "human state")
            values = values - 0.5 * np.sum((self.states[states] - z) ** 2, axis=1) / cfg.emission_scale**2
        values = values - values.max()
        self.observed += 1
        self.active, self.values = self._pruned(states, values)

    def _advanced(self) -> tuple[np.ndarray, np.ndarray]:
        """States reachable in one step (stay, advance, skip) and their summed log beliefs."""
        targets, values = [], []
        room = self.lengths[self.demo[self.active]] - 1 - self.index[self.active]
        for shift, log_p in self._steps:
            inside = room >= shift
            targets.append(self.active[inside] + shift)
            values.append(self.values[inside] + log_p)
        targets, values = np.concatenate(targets), np.concatenate(values)
        order = np.argsort(targets, kind="stable")
        targets, values = targets[order], values[order]
        first = np.flatnonzero(np.concatenate([[True], targets[1:] != targets[:-1]]))
        return targets[first], _group_log_sum(values, first)

    def _pruned(self, states: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        demos, first = _groups(self.demo[states])
        sizes = np.diff(np.append(first, states.shape[0]))  # each demonstration's states
        demo_best = np.maximum.reduceat(values, first)
        keep = values >= np.repeat(demo_best, sizes) - cfg.state_beam
        likelihood = _group_log_sum(values, first, demo_best)
        task = self.task_of_demo[demos]
        task_likelihood = np.full(len(self.db.tasks), -np.inf)
        np.logaddexp.at(task_likelihood, task, likelihood)
        best_in_task = np.full(len(self.db.tasks), -np.inf)
        np.maximum.at(best_in_task, task, likelihood)
        tempered = cfg.sharpness * (likelihood - best_in_task[task]) / self.observed
        alive = (task_likelihood[task] >= task_likelihood.max() - cfg.task_beam) & (tempered >= -cfg.demo_beam)
        keep &= np.repeat(alive, sizes)
        return states[keep], values[keep]

    def demonstration_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """Per demonstration: log-likelihood ``(D,)`` (``-inf`` once dropped) and most probable index ``(D,)``."""
        if self.active is None:
            raise RuntimeError("no human state observed yet")
        demos, first = _groups(self.demo[self.active])
        log_likelihood = np.full(self.lengths.shape[0], -np.inf)
        best = np.maximum.reduceat(self.values, first)
        log_likelihood[demos] = _group_log_sum(self.values, first, best)
        hits = np.flatnonzero(self.values == np.repeat(best, np.diff(np.append(first, self.active.shape[0]))))
        first_hit = hits[np.unique(self.demo[self.active[hits]], return_index=True)[1]]
        index = np.zeros(self.lengths.shape[0], dtype=np.int64)
        index[demos] = self.index[self.active[first_hit]]
        return log_likelihood, index


@lru_cache(maxsize=16)
def _unit_steps(points: int) -> np.ndarray:
    """``linspace(0, 1, points)``, made once per count (read-only)."""
    u = np.linspace(0.0, 1.0, points)
    u.setflags(write=False)
    return u


def _group_log_sum(values: np.ndarray, first: np.ndarray, best: np.ndarray | None = None) -> np.ndarray:
    """``log(sum(exp(values)))`` of each run of finite ``values`` starting at ``first`` (its maxima
    ``best``, when known): one ``exp`` a value and one ``log`` a run, where ``logaddexp.reduceat``
    took an ``exp`` and a ``log1p`` a value, and with many tasks most of an update's time."""
    best = np.maximum.reduceat(values, first) if best is None else best
    sizes = np.diff(np.append(first, values.shape[0]))
    return best + np.log(np.add.reduceat(np.exp(values - np.repeat(best, sizes)), first))


def _groups(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct labels of a sorted array and where each run of them starts."""
    first = np.flatnonzero(np.concatenate([[True], labels[1:] != labels[:-1]]))
    return labels[first], first


class HDBTrackMethod:
    """HDB with demonstration tracking: whole-observation recognition and blended, conditioned answers."""

    name = "hdb_track"

    def __init__(self, tracking: TrackingConfig | None = None, database: DatabaseConfig | None = None) -> None:
        self.config = tracking or TrackingConfig()
        # The tracker reads the database's samples, scaler and tasks, not its tree: fitting builds
        # only the root unless asked for more (a model file built for ``hdb`` works too).
        self.database_config = database or DatabaseConfig(max_levels=1)
        self._tracker: DemonstrationTracker | None = None

    def fit(self, demos: Sequence[Demonstration]) -> HDBTrackMethod:
        return self.use(HierarchicalDatabase(self.database_config).fit(demos))

    def use(self, db: HierarchicalDatabase) -> HDBTrackMethod:
        """Track the demonstrations stored in an already built database."""
        self.db = db
        self._tracker = DemonstrationTracker(db, self.config)
        self._robot_positions = db.robot[:, 0::2]
        self._human_positions = db.human[:, 0::2]
        self._human_variance = float(self._human_positions.var(axis=0).mean())
        self._human_noise = self.config.human_noise * self._human_variance
        task_of_demo = self._tracker.task_of_demo
        tasks = [np.flatnonzero(task_of_demo == t) for t in range(len(db.tasks))]
        self._reach = [self._demonstrated_reach(demos) for demos in tasks]
        # Positions no demonstration moves tell nothing, and their variance (0) would scale every
        # noise level to 0 and make the conditioning on them singular: they are not conditioned on.
        self._robot_moves = not constant_columns(self._robot_positions).all()
        self._human_moves = self.config.use_human and not constant_columns(self._human_positions).all()
        self._robot_noise = [self._robot_noise_by_phase(demos) for demos in tasks] if self._robot_moves else []
        self._current_noise = [self._current_noise_by_phase(demos) for demos in tasks] if self._human_moves else []
        self.reset()
        return self

    @property
    def tracker(self) -> DemonstrationTracker:
        if self._tracker is None:
            raise RuntimeError("the method is not fitted: call fit(demos) or use(database)")
        return self._tracker

    def reset(self) -> None:
        self.tracker.reset()
        self._observed = np.empty((64, self._human_positions.shape[1]))  # grows by doubling
        self._count = 0

    def observe(self, human_state: np.ndarray) -> None:
        self.tracker.observe(human_state)  # checks the state before anything changes
        human_state = np.asarray(human_state, dtype=float)
        if self._count == self._observed.shape[0]:
            self._observed = np.concatenate([self._observed, np.empty_like(self._observed)])
        self._observed[self._count] = human_state[0::2]
        self._count += 1

    def predict(self, robot_state: np.ndarray) -> Prediction:
        cfg, tracker = self.config, self.tracker
        log_likelihood, index = tracker.demonstration_estimates()
        task_likelihood = np.full(len(self.db.tasks), -np.inf)
        np.logaddexp.at(task_likelihood, tracker.task_of_demo, log_likelihood)
        task_posterior = np.exp(task_likelihood - task_likelihood.max())
        task_posterior /= task_posterior.sum()
        order = np.argsort(-task_posterior, kind="stable")[: cfg.blend_tasks]
        ranked = [int(t) for t in order if task_posterior[t] >= _NEGLIGIBLE * task_posterior[order[0]]]
        state = checked_state(robot_state, self.db.robot.shape[1], "robot state")
        answers = [self._task_answer(task, log_likelihood, index, state) for task in ranked]
        points, duration, made_of = answers[0]
        share = [1.0]
        if len(answers) > 1:
            share = (task_posterior[ranked] / task_posterior[ranked].sum()).tolist()
            points = sum(w * task_points for w, (task_points, _, _) in zip(share, answers, strict=True))
            duration = float(sum(w * task_duration for w, (_, task_duration, _) in zip(share, answers, strict=True)))
        task = ranked[0]
        return Prediction(
            robot_path=TimedPath(np.linspace(0.0, duration, cfg.path_points), points, duration),
            task=self.db.tasks[task],
            task_confidence=float(task_posterior[task]),
            info={
                **made_of,
                "duration": duration,
                "blended_tasks": [self.db.tasks[t] for t in ranked],
                "task_shares": share,
                "live_states": int(tracker.active.shape[0]),
            },
        )

    def _task_answer(
        self, task: int, log_likelihood: np.ndarray, index: np.ndarray, state: np.ndarray
    ) -> tuple[np.ndarray, float, dict]:
        """One task's answer: its tracked demonstrations' robot remainders blended and conditioned.

        Returns the path's points ``(path_points, d_r)``, its duration and what it was made of.
        """
        cfg, tracker = self.config, self.tracker
        demos = np.flatnonzero((tracker.task_of_demo == task) & np.isfinite(log_likelihood))
        log_likelihood, index = log_likelihood[demos], index[demos]
        n = max(tracker.observed, 1)
        weights = np.exp(cfg.sharpness * (log_likelihood - log_likelihood.max()) / n)
        weights /= weights.sum()

        lengths = tracker.lengths[demos]
        remainders = self._resampled(self._robot_positions, demos, index, lengths - 1, cfg.path_points)
        low, high = cfg.pace_bounds
        pace = np.clip((index + 1 + cfg.pace_prior) / (n + cfg.pace_prior), low, high)
        duration = max(float(weights @ ((lengths - 1 - index) * self.db.period / pace)), 2 * self.db.period)
        flat = remainders.reshape(demos.shape[0], -1)
        convex = blend = weights @ flat  # (M * d_r,)

        phase = float(weights @ (index / (lengths - 1)))
        if self._human_moves:
            features = self._human_features(demos, index)
            observed = self._observed[np.linspace(0, self._count - 1, cfg.human_features).round().astype(int)]
            observed = np.append(observed.ravel(), self._observed[self._count - 1])
            noise = np.diag(self._human_feature_noise(_at_phase(self._current_noise[task], phase)))
            blend = blend + _correction(features, flat, observed - weights @ features, noise, cfg.condition_ridge)

        d_r = state.shape[0] // 2
        if self._robot_moves:
            level = _at_phase(self._robot_noise[task], phase)
            along = _along_path(state[1::2], cfg.phase_uncertainty, duration, level)
            noise = level * np.eye(d_r) + np.outer(along, along)
            blend = blend + _correction(flat[:, :d_r], flat, state[0::2] - blend[:d_r], noise, cfg.condition_ridge)
        blend = _within(*self._reach[task], convex, blend)
        made_of = {
            "demonstrations": demos.tolist(),
            "weights": weights.tolist(),
            "indices": index.tolist(),
            "phase": phase,
        }
        return blend.reshape(cfg.path_points, d_r), duration, made_of

    def _demonstrated_reach(self, demos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounds ``(path_points * d_r,)`` of an answer of the task of ``demos``: their range of
        robot positions, widened by ``REACH`` of it on either side, at every point of the path."""
        rows = np.concatenate([np.arange(self.db.offsets[d], self.db.offsets[d + 1]) for d in demos])
        low, high = self._robot_positions[rows].min(axis=0), self._robot_positions[rows].max(axis=0)
        margin = REACH * (high - low)
        return np.tile(low - margin, self.config.path_points), np.tile(high + margin, self.config.path_points)

    def _resampled(
        self, series: np.ndarray, demos: np.ndarray, first: np.ndarray, last: np.ndarray, points: int
    ) -> np.ndarray:
        """Rows ``first .. last`` of each of ``demos``' part of ``series``, at ``points`` even steps."""
        u = _unit_steps(points)
        fractional = first[:, None] + u[None, :] * (last - first)[:, None]
        low = np.minimum(np.floor(fractional).astype(np.int64), last[:, None])
        high = np.minimum(low + 1, last[:, None])
        frac = (fractional - low)[..., None]
        start = self.db.offsets[demos, None]
        return series[start + low] * (1 - frac) + series[start + high] * frac

    def _human_features(self, demos: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Per demonstration ``(D, k)``: its human positions at ``human_features`` even steps up to
        ``index``, then its current one (the observation's counterparts, in the same order)."""
        evenly = self._resampled(self._human_positions, demos, np.zeros_like(index), index, self.config.human_features)
        current = self._human_positions[self.db.offsets[demos] + index]
        return np.hstack([evenly.reshape(demos.shape[0], -1), current])

    def _human_feature_noise(self, current_level: float) -> np.ndarray:
        """Noise variance of each human feature: fixed for the evenly spaced, ``current_level`` for the current."""
        d_h = self._human_positions.shape[1]
        return np.append(np.full(self.config.human_features * d_h, self._human_noise), np.full(d_h, current_level))

    def _robot_noise_by_phase(self, demos: np.ndarray) -> np.ndarray:
        """Robot position noise per phase for one task's ``demos``, chosen by leave-one-out over them.

        Early in a movement the robot's position says little about where it will go and a strong
        conditioning follows noise; late it says nearly everything. Which level predicts a held-out
        demonstration's remainder from its position best is decided on the demonstrations alone.
        """
        d_r = self._robot_positions.shape[1]
        levels = np.array(self.config.robot_noise_levels) * float(self._robot_positions.var(axis=0).mean())
        return self._noise_by_phase(
            demos,
            lambda index, remainders: remainders[:, :d_r],
            lambda level: level * np.eye(d_r),
            levels,
        )

    def _current_noise_by_phase(self, demos: np.ndarray) -> np.ndarray:
        """Noise of the person's current position per phase for one task's ``demos``, by leave-one-out.

        Where the hand is going decides the robot's goal (a handover), the current position says
        ever more as the reach goes on; where it does not (LASA pairs made by index), the
        leave-one-out keeps it weak. Unlike the robot's position, which measures the very quantity
        predicted, the person's is evidence only where the task makes it so: the level is chosen by
        the one-standard-error rule (on the ten LASA pairs, six demonstrations each, the plain
        minimum made the answers worse at 5-15 % observed; docs/HDB_TRACK.md).
        """
        levels = np.array(self.config.current_noise_levels) * self._human_variance
        return self._noise_by_phase(
            demos,
            lambda index, remainders: self._human_features(demos, index),
            lambda level: np.diag(self._human_feature_noise(level)),
            levels,
            one_standard_error=True,
        )

    def _noise_by_phase(
        self, demos: np.ndarray, features_at, noise_of, levels: np.ndarray, one_standard_error: bool = False
    ) -> np.ndarray:
        """The level of ``levels`` that best predicts a held-out demonstration's robot remainder, per phase.

        At each of ``noise_phases`` phases every demonstration of ``demos`` is held out in turn and
        its remainder predicted by conditioning the others' on its ``features_at(index, remainders)``
        (rows per demonstration) with noise ``noise_of(level)``; with fewer than three
        demonstrations there is nothing to hold out and the weakest level is used. A phase's choice
        pools the errors of its ``noise_smoothing`` neighbours on either side: on a handful of
        demonstrations one phase's leave-one-out is noisy, and a level that wins it by chance (a
        strong one, early, where the demonstrations barely differ) misleads the answer. With
        ``one_standard_error`` the weakest level within one standard error of the best mean error
        is taken (the one-standard-error rule), for the same reason.
        """
        cfg = self.config
        lengths = self.tracker.lengths[demos]
        d = demos.shape[0]
        if d < 3:
            return np.full(cfg.noise_phases, levels.max())
        noises = np.stack([noise_of(level) for level in levels])
        errors = np.zeros((cfg.noise_phases, d, levels.shape[0]))
        for g, phase in enumerate(np.linspace(0.0, 1.0, cfg.noise_phases)):
            index = np.round(phase * (lengths - 1)).astype(np.int64)
            flat = self._resampled(self._robot_positions, demos, index, lengths - 1, cfg.path_points).reshape(d, -1)
            features = features_at(index, flat)
            for held in range(d):
                cancel.check("fitting hdb_track's noise levels")  # quadratic in the demonstrations: a long fit
                others, others_features = np.delete(flat, held, axis=0), np.delete(features, held, axis=0)
                conditioning = _Conditioning(others_features, others, cfg.condition_ridge)
                offset = features[held] - conditioning.observed_mean
                predicted = conditioning.target_mean + conditioning.corrections(offset, noises)
                errors[g, held] = np.mean((predicted - flat[held]) ** 2, axis=1)
        chosen = np.empty(cfg.noise_phases)
        for g in range(cfg.noise_phases):
            pooled = errors[max(0, g - cfg.noise_smoothing) : g + cfg.noise_smoothing + 1].mean(axis=0)
            mean = pooled.mean(axis=0)
            best = int(np.argmin(mean))
            if one_standard_error:
                within = mean <= mean[best] + pooled[:, best].std(ddof=1) / np.sqrt(d)
                best = int(np.flatnonzero(within)[np.argmax(levels[within])])  # the weakest of them
            chosen[g] = levels[best]
        return chosen


def _at_phase(by_phase: np.ndarray, phase: float) -> float:
    """The value of a per-phase table ``(G,)`` (phases evenly over [0, 1]) nearest ``phase``."""
    return float(by_phase[int(round(phase * (by_phase.shape[0] - 1)))])


def _along_path(velocity: np.ndarray, uncertainty: float, seconds: float, level: float) -> np.ndarray:
    """The robot's along-path spread ``velocity * uncertainty * seconds`` ``(d_r,)``, shortened to
    ``sqrt(MAX_NOISE_RATIO * level)`` where it is longer (``level``: the robot's position noise)."""
    spread = math.hypot(*(v * uncertainty * seconds for v in velocity.tolist()))  # Python floats: inf, no warning
    most = math.sqrt(MAX_NOISE_RATIO * level)
    if spread <= most:
        return velocity * uncertainty * seconds
    direction = velocity / np.abs(velocity).max()  # a velocity of 1e308 has no norm in floats
    return direction * (most / np.linalg.norm(direction))


def _within(low: np.ndarray, high: np.ndarray, convex: np.ndarray, answer: np.ndarray) -> np.ndarray:
    """``answer`` unless the conditioning's corrections ``answer - convex`` take it beyond ``low`` or
    ``high``; then the ``convex`` blend (within them, to rounding) plus the corrections scaled back
    until they do not."""
    correction = answer - convex
    out = ((answer > high) & (correction > 0)) | ((answer < low) & (correction < 0))
    if not out.any():
        return answer
    bound = np.where(correction[out] > 0, high[out], low[out])
    scale = max(0.0, float(np.min((bound - convex[out]) / correction[out])))
    return np.clip(convex + scale * correction, low, high)


def _correction(
    observed_samples: np.ndarray, target_samples: np.ndarray, innovation: np.ndarray, noise: np.ndarray, ridge: float
) -> np.ndarray:
    """Gaussian conditioning with the demonstrations as samples: ``C_to (C_oo + R + N)^-1 innovation``.

    ``observed_samples (D, k)`` and ``target_samples (D, m)`` are the demonstrations' values of
    the observed and the predicted quantities; ``R`` shrinks ``C_oo`` by ``ridge`` of its diagonal.
    """
    return _Conditioning(observed_samples, target_samples, ridge).correction(innovation, noise)


class _Conditioning:
    """``_correction``'s covariances, made once for corrections at several noise levels (the
    leave-one-out tries every level on the same demonstrations)."""

    def __init__(self, observed_samples: np.ndarray, target_samples: np.ndarray, ridge: float) -> None:
        self.count = observed_samples.shape[0]
        self.observed_mean, self.target_mean = observed_samples.mean(axis=0), target_samples.mean(axis=0)
        self.observed_dev = observed_samples - self.observed_mean
        self.target_dev = target_samples - self.target_mean
        c_oo = self.observed_dev.T @ self.observed_dev / self.count
        self.c_oo = c_oo + ridge * np.diag(np.diag(c_oo))

    def correction(self, innovation: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """The correction ``(m,)`` of ``innovation (k,)`` at ``noise (k, k)``."""
        solved = np.linalg.solve(self.c_oo + noise, innovation)
        return self.target_dev.T @ (self.observed_dev @ solved) / self.count

    def corrections(self, innovation: np.ndarray, noises: np.ndarray) -> np.ndarray:
        """The corrections ``(L, m)`` at each of ``noises (L, k, k)``, in a few calls: what the
        leave-one-out ranks levels by (it may differ from ``correction`` in the last bits)."""
        solved = np.linalg.solve(self.c_oo + noises, np.broadcast_to(innovation, noises.shape[:2])[..., None])
        return (self.observed_dev @ solved[..., 0].T).T @ self.target_dev / self.count
