"""One method interface, offline and live: fit on demonstrations, observe, predict.

A method is fitted on demonstrations, then ``observe(human_state)`` is called once per database
period and ``predict(robot_state)`` returns a timed robot path on demand. ``synthesise`` turns
any such path into the trajectory sent to the robot. The evaluation runner and the ROS nodes
drive the very same objects, so what is measured offline is what runs live.
"""

from __future__ import annotations

import ast
import dataclasses
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hdb_collab.core.database import DatabaseConfig, HierarchicalDatabase
from hdb_collab.core.demonstrations import Demonstration, check_consistent, checked_state, positions_of
from hdb_collab.core.recognition import Recogniser, RecognitionConfig
from hdb_collab.core.trajectory import TimedPath, at_phase


@dataclass(frozen=True, eq=False)
class Prediction:
    """A method's answer: the timed robot path, and the predicted human positions if it has them."""

    robot_path: TimedPath
    human_path: np.ndarray | None = None  # (P, len(human_axes)) positions
    cost: float | None = None  # recognition cost where the method has one (lower is better)
    task: str | None = None  # the recognised task, for methods that tell tasks apart
    task_confidence: float | None = None  # its posterior probability, where the method has one
    info: dict = field(default_factory=dict)


class Method(Protocol):
    """What every method (HDB, IP, the mean baseline, later variants) implements."""

    name: str

    def fit(self, demos: Sequence[Demonstration]) -> Method: ...

    def reset(self) -> None:
        """Forget what was observed: a new movement starts."""

    def observe(self, human_state: np.ndarray) -> None:
        """One raw human state ``(d_h,)``, sampled on the demonstrations' period."""

    def predict(self, robot_state: np.ndarray) -> Prediction:
        """Answer from the robot's current state ``(d_r,)`` (positions and velocities interleaved)."""
        ...


class HDBMethod:
    """The paper's method: hierarchical database search over a sliding window (DESIGN.md 2-4)."""

    name = "hdb"

    def __init__(self, database: DatabaseConfig | None = None, recognition: RecognitionConfig | None = None) -> None:
        self.database_config = database or DatabaseConfig()
        self.recognition_config = recognition or RecognitionConfig()
        self.db: HierarchicalDatabase | None = None
        self._recogniser: Recogniser | None = None

    def fit(self, demos: Sequence[Demonstration]) -> HDBMethod:
        return self.use(HierarchicalDatabase(self.database_config).fit(demos))

    def use(self, db: HierarchicalDatabase) -> HDBMethod:
        """Adopt an already built database (a loaded model file)."""
        self.db = db
        self._recogniser = Recogniser(db, self.recognition_config)
        self._task_shares: dict[int, np.ndarray] = {}
        return self

    @property
    def recogniser(self) -> Recogniser:
        if self._recogniser is None:
            raise RuntimeError("the method is not fitted: call fit(demos) or use(database)")
        return self._recogniser

    def reset(self) -> None:
        self.recogniser.reset()

    def observe(self, human_state: np.ndarray) -> None:
        self.recogniser.observe(human_state)

    def predict(self, robot_state: np.ndarray) -> Prediction:
        recogniser = self.recogniser  # refuses an unfitted method
        checked_state(robot_state, self.db.robot.shape[1], "robot state")  # unused, but refused as the others refuse it
        result = recogniser.recognise()
        shares = self._tasks_of_nodes(result.level - 1)[result.sequence[-1]]
        task = int(np.argmax(shares))
        return Prediction(
            robot_path=result.robot_path,
            human_path=positions_of(result.human_path_states),
            cost=result.cost,
            task=self.db.tasks[task],
            task_confidence=float(shares[task]),
            info={"level": result.level, "sequence": result.sequence.tolist()},
        )

    def _tasks_of_nodes(self, level: int) -> np.ndarray:
        """``(K, tasks)``: the share of each task among a node's samples (the recognised task is the
        most frequent one in the node the person is in)."""
        if level not in self._task_shares:
            db, labels = self.db, self.db.levels[level].labels
            tasks = np.array([db.tasks.index(task) for task in db.demo_tasks])[db.demo_of_sample()]
            k, n = db.levels[level].size, len(db.tasks)
            counts = np.bincount(labels * n + tasks, minlength=k * n).reshape(k, n)
            self._task_shares[level] = counts / counts.sum(axis=1, keepdims=True)
        return self._task_shares[level]


class MeanDemonstrationMethod:
    """The trivial baseline: the training robot demos averaged over phase, read at elapsed time.

    Phase is the elapsed time over the mean training duration, clipped at 1 (DESIGN.md 6).
    """

    name = "mean"

    def __init__(self, phase_samples: int = 200) -> None:
        if phase_samples < 2:
            raise ValueError(f"phase_samples must be at least 2 (the start and the end), got {phase_samples}")
        self.phase_samples = phase_samples
        self._observed = 0

    def fit(self, demos: Sequence[Demonstration]) -> MeanDemonstrationMethod:
        check_consistent(demos)
        phase = np.linspace(0.0, 1.0, self.phase_samples)
        curves = [at_phase(demo.robot_positions, phase) for demo in demos]
        self.period = demos[0].period
        self.human_size, self.robot_size = demos[0].human.shape[1], demos[0].robot.shape[1]
        self.duration = float(np.mean([demo.duration for demo in demos]))
        self.phase = phase
        self.mean_robot = np.mean(curves, axis=0)
        self.reset()
        return self

    def reset(self) -> None:
        self._observed = 0

    def _check_fitted(self) -> None:
        if not hasattr(self, "mean_robot"):
            raise RuntimeError("the method is not fitted: call fit(demos)")

    def observe(self, human_state: np.ndarray) -> None:
        self._check_fitted()
        checked_state(human_state, self.human_size, "human state")  # unused, but refused as the others refuse it
        self._observed += 1

    def predict(self, robot_state: np.ndarray) -> Prediction:
        self._check_fitted()
        checked_state(robot_state, self.robot_size, "robot state")  # unused, but refused as the others refuse it
        elapsed = max(self._observed - 1, 0) * self.period
        now = min(elapsed / self.duration, 1.0)
        ahead = self.phase > now
        phases = np.concatenate([[now], self.phase[ahead]])
        points = np.stack([np.interp(phases, self.phase, c) for c in self.mean_robot.T], axis=1)
        times = (phases - now) * self.duration
        return Prediction(robot_path=TimedPath(times, points, duration=float(times[-1])))


def _interaction_primitives(**parameters) -> Method:
    """Imported on use: the IP module builds on ``Prediction`` defined here."""
    from hdb_collab.core.interaction_primitives import InteractionPrimitives

    return InteractionPrimitives(**parameters)


def _ip_mixture(**parameters) -> Method:
    """Imported on use, like ``ip``: one IP per task, the task chosen by likelihood."""
    from hdb_collab.core.interaction_primitives import IPMixture

    return IPMixture(**parameters)


def _hdb_track(**parameters) -> Method:
    """Imported on use: the tracking module builds on ``Prediction`` defined here."""
    from hdb_collab.core.tracking import HDBTrackMethod

    return HDBTrackMethod(**parameters)


def _hdb_track_no_human(**parameters) -> Method:
    """The ablation of ``hdb_track``: the same method with the human input replaced by elapsed time."""
    from dataclasses import replace

    from hdb_collab.core.tracking import HDBTrackMethod, TrackingConfig

    tracking = replace(parameters.pop("tracking", None) or TrackingConfig(), use_human=False)
    return HDBTrackMethod(tracking=tracking, **parameters)


def _hdb_no_human(**parameters) -> Method:
    """The ablation of ``hdb``: the database built on, and recognising, elapsed time (core/ablations.py)."""
    from hdb_collab.core.ablations import ElapsedTimeHDB

    return ElapsedTimeHDB(**parameters)


def _ip_no_human(**parameters) -> Method:
    """The ablation of ``ip``: conditioned on nothing, phase from elapsed time (core/ablations.py)."""
    from hdb_collab.core.ablations import UnconditionedIP

    return UnconditionedIP(**parameters)


METHODS: dict[str, Callable[[], Method]] = {
    "hdb": HDBMethod,
    "hdb_no_human": _hdb_no_human,
    "hdb_track": _hdb_track,
    "hdb_track_no_human": _hdb_track_no_human,
    "ip": _interaction_primitives,
    "ip_mixture": _ip_mixture,
    "ip_no_human": _ip_no_human,
    "mean": MeanDemonstrationMethod,
}


def make_method(name: str, **parameters) -> Method:
    """A new, unfitted method registered under ``name``."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; registered methods: {', '.join(sorted(METHODS))}")
    return METHODS[name](**parameters)


def method_arguments(name: str, options: Sequence[str]) -> dict[str, object]:
    """``make_method`` arguments of method ``name`` from ``field=value`` settings (``ValueError`` if unusable).

    A field is one of the method's hyper-parameter dataclasses (``blend_tasks=1`` for hdb_track's
    ``TrackingConfig``; ``tracking.blend_tasks=1`` where two of them have a field of that name)
    or a plain constructor argument; unset fields keep the method's defaults. Values are Python
    literals (a bare word is a string), type-checked against the field, then validated by the
    dataclass itself: a node or a command line can choose hyper-parameters without code.
    """
    method = make_method(name)
    hints = typing.get_type_hints(type(method).__init__)
    defaults = {type(v): v for v in vars(method).values() if dataclasses.is_dataclass(v) and not isinstance(v, type)}
    groups, plain = {}, {}  # argument -> its dataclass type, or its scalar type
    for argument, hint in hints.items():
        if argument == "return":
            continue
        union = typing.get_origin(hint) in (typing.Union, types.UnionType)  # X | None, Optional[X]
        kinds = [k for k in typing.get_args(hint) if k is not type(None)] if union else [hint]
        if dataclasses.is_dataclass(kinds[0]):
            groups[argument] = kinds[0]
        else:
            plain[argument] = kinds[0]
    fields: dict[str, dict[str, object]] = {}
    arguments: dict[str, object] = {}
    for option in (o.strip() for o in options):
        if not option:
            continue
        key, equals, text = option.partition("=")
        key = key.strip()
        if not equals or not key:
            raise ValueError(f"{name} option {option!r}: expected field=value{_split_hint(option)}")
        prefix, _, field_name = key.rpartition(".")
        owners = [g for g, kind in groups.items() if prefix in ("", g) and field_name in kind.__dataclass_fields__]
        if key in plain and not owners:
            arguments[key] = _literal(name, option, text, plain[key])
            continue
        if len(owners) != 1:
            known = sorted({f.name for g in groups.values() for f in dataclasses.fields(g)} | set(plain))
            problem = "is ambiguous: prefix its group" if owners else "is not a setting of it"
            raise ValueError(f"{name} option {option!r}: {field_name!r} {problem}; settings: {', '.join(known)}")
        (group,) = owners
        kind = typing.get_type_hints(groups[group])[field_name]
        fields.setdefault(group, {})[field_name] = _literal(name, option, text, kind)
    for group, values in fields.items():
        try:
            arguments[group] = dataclasses.replace(defaults.get(groups[group], groups[group]()), **values)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{name} options {sorted(values)}: {error}") from None
    if not arguments:
        return arguments
    # Built now, not in a worker later: a constructor validates its arguments, and a variant that
    # fixes a setting (``hdb_track_no_human``'s ``use_human``) would override the option unsaid.
    try:
        built = make_method(name, **arguments)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} options {sorted(arguments)}: {error}") from None
    for group, values in fields.items():
        made = next((v for v in vars(built).values() if isinstance(v, groups[group])), None)
        if made is not None and (fixed := sorted(f for f, value in values.items() if getattr(made, f) != value)):
            raise ValueError(f"{name} fixes {', '.join(fixed)}: an option cannot set it")
    return arguments


def _literal(name: str, option: str, text: str, kind: object) -> object:
    """``text`` as a value of type ``kind`` (a bare word reads as a string; lists become tuples)."""
    try:
        value = ast.literal_eval(text.strip())
    except (ValueError, SyntaxError):
        value = text.strip()
    base = typing.get_origin(kind) or kind
    if base is tuple and isinstance(value, list | tuple):
        value = tuple(value)
    if base is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if isinstance(base, type) and (not isinstance(value, base) or (base is int and isinstance(value, bool))):
        kind_name = getattr(base, "__name__", base)
        raise ValueError(f"{name} option {option!r}: expected a value of type {kind_name}{_split_hint(text)}")
    return value


def _split_hint(text: str) -> str:
    """Why a fragment like ``(-0.5`` arrives: a ROS parameter reads ``[a=(1, 2)]`` as YAML and splits it at commas."""
    if all(text.count(a) == text.count(b) for a, b in ("()", "[]")):
        return ""
    return " (split at a comma? quote each option in the parameter: \"method_options:=['field=(1, 2)']\")"
