"""The paper's LOOCV comparison (DESIGN.md 6): any registered method, two protocols, two timings.

Per pair and fold, each method is fitted on the six other demonstrations and the left-out human
demo is fed to it through the live front end (``HumanStream``, positions stamped ``k t_D``), so
what is measured offline is what a node would do. Every answer is ``synthesise(robot_path,
current_joints, t_D, current_velocity)``, from the robot's whole state, timed together with
``predict`` and compared with the true robot remainder by arc length.

- ``paper``: at each condition the robot is at the left-out robot demo's true state.
- ``closed_loop``: the robot starts at the left-out robot demo's first state and moves only as
  the method's answers make it; the method answers at the first observed instant and then every
  ``update_every`` samples, and a simulated robot follows the newest answer. At each condition
  an answer is given from the robot's own state and scored; it is followed only if that instant
  is an update, so the executed movement depends on ``update_every`` alone. The executed
  movement is scored against the whole true robot demo.
"""

from __future__ import annotations

import queue
import signal
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, is_dataclass, replace
from functools import lru_cache
from typing import TypeVar

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from hdb_collab.core import strict_json
from hdb_collab.core.demonstrations import Demonstration, first_repeated
from hdb_collab.core.methods import METHODS, Method, Prediction
from hdb_collab.core.metrics import arc_length_mse, time_aligned_mse
from hdb_collab.core.stop_signals import held_signals
from hdb_collab.core.stream import HumanStream
from hdb_collab.core.synthesis import synthesise
from hdb_collab.core.trajectory import Trajectory
from hdb_collab.datasets import DEFAULT_PAIRS, TIMINGS, load_pair, load_tasks
from hdb_collab.datasets.specs import task_label

DEFAULT_CONDITIONS: tuple[int, ...] = (5, 10, 15, 20, 25, 35, 50, 75, 90)
DEFAULT_METHODS: tuple[str, ...] = ("hdb", "ip", "mean")
PROTOCOLS: tuple[str, ...] = ("paper", "closed_loop")

MethodFactory = Callable[[], Method]


@dataclass(frozen=True)
class EvaluationConfig:
    """What is compared: pairs, observed percentages, methods (registered names), timing, protocol."""

    pairs: tuple[str, ...] = DEFAULT_PAIRS
    conditions: tuple[float, ...] = DEFAULT_CONDITIONS
    methods: tuple[str, ...] = DEFAULT_METHODS
    timing: str = "recorded"
    protocol: str = "paper"
    update_every: int = 10
    arc_points: int = 100
    multi: bool = False  # one database of all pairs' demonstrations; the method must tell the task

    def __post_init__(self) -> None:
        object.__setattr__(self, "pairs", tuple(task_label(pair) for pair in self.pairs))
        object.__setattr__(self, "conditions", tuple(sorted(self.conditions)))  # figures read them in order
        object.__setattr__(self, "methods", tuple(self.methods))
        if not self.pairs or not self.methods or not self.conditions:
            raise ValueError("pairs, methods and conditions must not be empty")
        if any(not 0 < c < 100 for c in self.conditions):
            raise ValueError(f"conditions are observed percentages in (0, 100), got {list(self.conditions)}")
        for name, values in (("pairs", self.pairs), ("conditions", self.conditions), ("methods", self.methods)):
            if (repeated := first_repeated(values)) is not None:
                raise ValueError(f"{name} must not repeat: {repeated!r} is given more than once")
        if self.timing not in TIMINGS:
            raise ValueError(f"unknown timing {self.timing!r}; choose one of {list(TIMINGS)}")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {self.protocol!r}; choose one of {list(PROTOCOLS)}")
        if self.update_every < 1 or self.arc_points < 2:
            raise ValueError(
                f"update_every must be >= 1 and arc_points >= 2, got {self.update_every}, {self.arc_points}"
            )


@dataclass
class Results:
    """Runs ``{pair, fold, condition, method, mse, seconds}`` and, in closed loop, executed errors."""

    config: EvaluationConfig
    runs: list[dict] = field(default_factory=list)
    executed: list[dict] = field(default_factory=list)
    method_parameters: dict = field(default_factory=dict)

    def values(self, method: str, condition: float, key: str) -> np.ndarray:
        return np.array([r[key] for r in self.runs if r["method"] == method and r["condition"] == condition])

    def summary(self) -> dict:
        """Per method and condition: statistics over all runs, i.e. every pair and fold alike."""
        summary = {}
        for method in self.config.methods:
            summary[method] = {}
            for condition in self.config.conditions:
                mse, seconds = self.values(method, condition, "mse"), self.values(method, condition, "seconds")
                summary[method][str(condition)] = {
                    "mse_mean": float(mse.mean()),
                    "mse_std": float(mse.std()),
                    "seconds_median": float(np.median(seconds)),
                    "seconds_mean": float(seconds.mean()),
                    "seconds_std": float(seconds.std()),
                    **(self._task_summary(method, condition) if self.config.multi else {}),
                }
        return summary

    def _task_summary(self, method: str, condition: float) -> dict:
        """Multi-task mode: how often the task was recognised, and the MSE with the oracle database."""
        runs = [r for r in self.runs if r["method"] == method and r["condition"] == condition]
        oracle = np.array([r["mse_oracle"] for r in runs])
        return {
            "task_accuracy": float(np.mean([r["task_recognised"] == r["task_true"] for r in runs])),
            "mse_oracle_mean": float(oracle.mean()),
            "mse_oracle_std": float(oracle.std()),
        }

    @classmethod
    def from_json(cls, document: dict) -> Results:
        """Results read back from a results.json document, its non-finite numbers written as strings
        (``strict_json``) or, in older files, as the bare tokens ``json.loads`` reads."""
        document = strict_json.decoded(document)
        parameters = dict(document["config"])
        method_parameters = parameters.pop("method_parameters")
        return cls(
            EvaluationConfig(**parameters),
            runs=document["runs"],
            executed=document.get("executed", []),
            method_parameters=method_parameters,
        )

    def to_json(self) -> dict:
        """The results.json document (``strict_json.dumps`` writes its non-finite numbers as strings)."""
        config = self.config
        document = {
            "pairs": list(config.pairs),
            "conditions": list(config.conditions),
            "methods": list(config.methods),
            "runs": self.runs,
            "summary": self.summary(),
            "config": {**asdict(config), "method_parameters": self.method_parameters},
            "protocol": config.protocol,
            "timing": config.timing,
        }
        if config.protocol == "closed_loop":
            document["executed"] = self.executed
        return document


def condition_samples(conditions: Sequence[float], length: int) -> list[int]:
    """Index of the last observed sample at each observed percentage (at least the second sample)."""
    return [max(1, int(round(c / 100.0 * (length - 1)))) for c in conditions]


class StreamFeed:
    """Streams a demo's human positions, stamped ``k t_D``, through ``HumanStream`` into a method.

    ``seconds``: the wall time of the newest ``push``, the sample into the stream and its states
    into ``observe``, part of the update it completes: hdb_track recognises there, its forward
    recursion running once per state.
    """

    def __init__(self, method: Method, demo: Demonstration) -> None:
        self.method, self.demo = method, demo
        self.stream = HumanStream(demo.period, len(demo.human_axes))
        self.seconds = 0.0
        method.reset()

    def push(self, k: int) -> None:
        start = time.perf_counter()
        for state in self.stream.push(k * self.demo.period, self.demo.human_positions[k]).states:
            self.method.observe(state)
        self.seconds = time.perf_counter() - start


def answer(method: Method, robot_state: np.ndarray, period: float) -> tuple[Trajectory, float, Prediction]:
    """The method's trajectory from ``robot_state`` and the wall time of ``predict`` + ``synthesise``.

    The DMP starts from the robot's whole state, position and velocity: the robot is moving (a
    robot replanned every few samples from rest would crawl, and an answer that starts at rest
    while the robot moves is one the robot cannot execute).
    """
    start = time.perf_counter()
    prediction = method.predict(robot_state)
    trajectory = synthesise(prediction.robot_path, robot_state[0::2], period, current_velocity=robot_state[1::2])
    return trajectory, time.perf_counter() - start, prediction


class SimulatedRobot:
    """A joint trajectory controller that follows the newest trajectory exactly, one ``t_D`` at a time."""

    def __init__(self, state: np.ndarray, period: float) -> None:
        self.state = np.array(state, dtype=float)
        self.period = period
        self.positions = [self.state[0::2].copy()]
        self._trajectory: Trajectory | None = None
        self._elapsed = 0.0

    def follow(self, trajectory: Trajectory) -> None:
        self._trajectory, self._elapsed = trajectory, 0.0

    @property
    def finished(self) -> bool:
        return self._trajectory is None or self._elapsed >= self._trajectory.duration - 1e-9

    def step(self) -> None:
        """Advance one period along the trajectory (held at its end, at rest, once it is done)."""
        if self._trajectory is None:
            self.state[1::2] = 0.0
        else:
            self._elapsed += self.period
            t, trajectory = self._elapsed, self._trajectory
            self.state[0::2] = [np.interp(t, trajectory.times, c) for c in trajectory.positions.T]
            if self.finished:
                self.state[1::2] = 0.0
            else:
                self.state[1::2] = [np.interp(t, trajectory.times, c) for c in trajectory.velocities.T]
        self.positions.append(self.state[0::2].copy())


@dataclass(frozen=True)
class Score:
    """One answer at one condition: its error, its time and the task the method recognised."""

    mse: float
    seconds: float
    task: str | None


def _score(
    feed: StreamFeed, state: np.ndarray, truth: np.ndarray, config: EvaluationConfig
) -> tuple[Score, Trajectory]:
    """The answer at the sample just pushed, timed as the whole update: that push, ``predict`` and
    ``synthesise``."""
    trajectory, seconds, prediction = answer(feed.method, state, feed.demo.period)
    mse = arc_length_mse(trajectory.positions, truth, config.arc_points)
    return Score(mse, feed.seconds + seconds, prediction.task), trajectory


def run_paper(method: Method, demo: Demonstration, config: EvaluationConfig) -> list[Score]:
    """A score per condition, the robot at the true state of the last observed instant."""
    feed = StreamFeed(method, demo)
    targets = condition_samples(config.conditions, len(demo))
    scores = {}
    for k in range(max(targets) + 1):
        feed.push(k)
        if k in targets:
            scores[k] = _score(feed, demo.robot[k], demo.robot_positions[k:], config)[0]
    return [scores[k] for k in targets]


def run_closed_loop(method: Method, demo: Demonstration, config: EvaluationConfig) -> tuple[list[Score], np.ndarray]:
    """A score per condition from the robot's own state, and the executed positions ``(K, d_r)``."""
    feed = StreamFeed(method, demo)
    robot = SimulatedRobot(demo.robot[0], demo.period)
    targets = condition_samples(config.conditions, len(demo))
    scores = {}
    for k in range(len(demo)):
        feed.push(k)
        update = k >= 1 and (k - 1) % config.update_every == 0  # from the first observed instant on
        if k in targets:
            scores[k], trajectory = _score(feed, robot.state, demo.robot_positions[k:], config)
            if update:
                robot.follow(trajectory)
        elif update:
            robot.follow(answer(method, robot.state, demo.period)[0])
        if k < len(demo) - 1:
            robot.step()
    while not robot.finished:
        robot.step()
    return [scores[k] for k in targets], np.array(robot.positions)


@dataclass(frozen=True)
class FoldTask:
    """One left-out demonstration (``fold`` of ``pair``), evaluated for every method."""

    config: EvaluationConfig
    pair: str
    fold: int
    factories: Mapping[str, MethodFactory]


@lru_cache(maxsize=4)
def _demonstrations(pairs: tuple[str, ...], timing: str, multi: bool, pair: str) -> tuple[Demonstration, ...]:
    """The demonstrations a fold draws on: its own pair's, or in multi-task mode every pair's."""
    return tuple(load_tasks(pairs, timing) if multi else load_pair(pair, timing))


def run_fold(task: FoldTask) -> tuple[list[dict], list[dict]]:
    """Runs and executed errors of one fold (single-threaded numerical libraries: folds run in parallel).

    In multi-task mode the method is fitted on every other demonstration of every pair and must
    tell the task; it is also fitted on its own task's six others alone (the oracle database), and
    both answers are scored.
    """
    config = task.config
    demos = _demonstrations(config.pairs, config.timing, config.multi, task.pair)
    # A spec's own demonstrations may hold several tasks (``handover:all``): only multi-task mode
    # picks the fold among the demonstrations of the fold's pair.
    test = [d for d in demos if d.task == task.pair][task.fold] if config.multi else demos[task.fold]
    training = [d for d in demos if d.name != test.name]
    same_task = [d for d in training if d.task == test.task]
    runs, executed = [], []
    with threadpool_limits(1):
        for name in config.methods:
            scores, positions = _run(task.factories[name]().fit(training), test, config)
            if config.multi:
                oracle, _ = _run(task.factories[name]().fit(same_task), test, config)
            if positions is not None:
                executed.append(
                    {
                        "pair": task.pair,
                        "fold": task.fold,
                        "method": name,
                        "executed_mse": arc_length_mse(positions, test.robot_positions, config.arc_points),
                        "executed_tmse": time_aligned_mse(positions, test.robot_positions),
                    }
                )
            for i, (condition, score) in enumerate(zip(config.conditions, scores, strict=True)):
                run = {
                    "pair": task.pair,
                    "fold": task.fold,
                    "condition": condition,
                    "method": name,
                    "mse": float(score.mse),
                    "seconds": float(score.seconds),
                }
                if config.multi:
                    run["task_true"] = test.task
                    run["task_recognised"] = score.task or ""
                    run["mse_oracle"] = float(oracle[i].mse)
                runs.append(run)
    return runs, executed


def _run(method: Method, test: Demonstration, config: EvaluationConfig) -> tuple[list[Score], np.ndarray | None]:
    """The protocol's scores, and in closed loop the executed robot positions."""
    if config.protocol == "paper":
        return run_paper(method, test, config), None
    return run_closed_loop(method, test, config)


def describe(method: Method) -> dict:
    """A method's hyper-parameters as recorded in results.json: its dataclass and scalar attributes."""
    described = {}
    for key, value in vars(method).items():
        if key.startswith("_"):
            continue
        if is_dataclass(value) and not isinstance(value, type):
            described[key] = asdict(value)
        elif isinstance(value, int | float | str | bool):
            described[key] = value
    return described


def task_specs(pairs: Sequence[str], timing: str) -> tuple[str, ...]:
    """One spec a task, as multi-task mode scores them: a spec holding several (``handover:all``)
    stands for its tasks (``handover:chest``, ...), each a spec of its own."""
    specs = []
    for pair in pairs:
        tasks = list(dict.fromkeys(demo.task for demo in load_pair(pair, timing)))
        specs.extend(tasks if len(tasks) > 1 else [pair])
    return tuple(dict.fromkeys(specs))


def evaluate(
    config: EvaluationConfig,
    factories: Mapping[str, MethodFactory] | None = None,
    jobs: int = 1,
    progress: bool = True,
) -> Results:
    """Every pair x fold x condition x method; ``factories`` defaults to the registered methods."""
    factories = dict(METHODS if factories is None else factories)
    missing = [name for name in config.methods if name not in factories]
    if missing:
        raise ValueError(f"unknown method(s) {missing}; registered methods: {', '.join(sorted(factories))}")
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    used = {name: factories[name] for name in config.methods}
    if config.multi:
        config = replace(config, pairs=task_specs(config.pairs, config.timing))
    tasks = [
        FoldTask(config, pair, fold, used)
        for pair in config.pairs
        for fold in range(len(load_pair(pair, config.timing)))
    ]  # in multi-task mode too: one fold per demonstration, now left out of the shared database
    results = Results(config, method_parameters={name: describe(used[name]()) for name in config.methods})
    bar = tqdm(total=len(tasks), desc="folds", unit="fold", disable=not progress)
    try:
        outcomes = run_in_workers(run_fold, tasks, jobs, bar.update)
    finally:
        bar.close()
    for runs, executed in outcomes:
        results.runs.extend(runs)
        results.executed.extend(executed)
    return results


Task, Outcome = TypeVar("Task"), TypeVar("Outcome")
WORKER_GRACE = 5.0  # s a terminated worker is given before it is killed


def run_in_workers(
    function: Callable[[Task], Outcome], tasks: Sequence[Task], jobs: int, done: Callable[[], object] = lambda: None
) -> list[Outcome]:
    """``function`` of every task (a fold), in order, ``done()`` after each; ``jobs`` above 1 in
    worker processes (``function`` and the tasks then go to them: picklable).

    Whatever ends the parent early (Ctrl-C, a fold's error) ends the pool at once: folds not started
    are cancelled, workers running one terminated (``shutdown(wait=True)``, the pool's ``with``, ran
    every fold left first). Workers ignore SIGINT, which a terminal sends them too: the parent alone
    acts on it. The stop signals wait while the workers are forked, so none finds a worker before it
    has set its handlers.
    """
    if jobs == 1:
        outcomes = []
        for task in tasks:
            outcomes.append(function(task))
            done()
        return outcomes
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_start_worker)  # forks at the first submit
    finished: queue.SimpleQueue[Future] = queue.SimpleQueue()  # a stop raises in its get, cleanly
    try:
        with held_signals():
            futures = {pool.submit(function, task): i for i, task in enumerate(tasks)}
            for future in futures:
                future.add_done_callback(finished.put)
        outcomes = [None] * len(tasks)
        for _ in tasks:
            future = finished.get()
            outcomes[futures[future]] = future.result()
            done()
    except BaseException:
        _abandon(pool)
        raise
    pool.shutdown()
    return outcomes


def _start_worker() -> None:
    """A worker's stop signals: SIGINT ignored (the parent acts on it), SIGTERM ends it (the default,
    not the parent's handler a fork inherits)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _abandon(pool: ProcessPoolExecutor) -> None:
    """End ``pool`` now: pending folds cancelled, running workers terminated (killed after
    ``WORKER_GRACE``) and reaped. ``ProcessPoolExecutor`` has no public way to terminate its workers
    before Python 3.14 (``terminate_workers``), hence its ``_processes``."""
    workers = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for worker in workers:
        worker.terminate()
    for worker in workers:
        worker.join(WORKER_GRACE)
        if worker.is_alive():
            worker.kill()
            worker.join()
