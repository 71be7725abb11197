"""Live recognition: timestamped human positions in, one prediction per window update out.

A *window update* is a sample that moves the window on by at least one database period once the
window is full (a sample between two grid instants adds no state and so no update). The method
can be swapped between updates (a new model): the recent samples (``history``, 1 s, or the old
model's window if longer; at most ``HISTORY_SAMPLES``, each stamp once) are kept and replayed into
the new method's stream, so a new window within that span is full at once and no update is lost,
even when the new model has another period.

``observe`` and ``predict`` are the two halves of ``push``: a caller that falls behind observes
every sample (the stream and the method's window need all of them) but predicts only for the
newest update (``live.worker``). ``ConfidenceGate`` withholds answers whose recognition cost says
the person is far from anything demonstrated.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from hdb_collab.core import cancel
from hdb_collab.core.database import HierarchicalDatabase
from hdb_collab.core.demonstrations import Demonstration
from hdb_collab.core.methods import HDBMethod, Method, Prediction, make_method, method_arguments
from hdb_collab.core.recognition import RecognitionConfig, SearchConfigError
from hdb_collab.core.stream import MAX_POSE_GAP, HumanStream, StreamError, StreamUpdate

NS = 1_000_000_000
REGAIN = 0.8  # once confidence is lost, answers are confident again only at this share of max_cost or below
CALIBRATION_WINDOWS = 300  # windows of the training demonstrations that set a model's cost scale
HISTORY_SAMPLES = 10_000  # recent samples kept for a swap at most (a second of poses at 10 kHz)


def method_for(
    db: HierarchicalDatabase, name: str, recognition: RecognitionConfig, options: Sequence[str] = ()
) -> Method:
    """The method ``name`` ready to observe: HDB uses the model's tree, any other is fitted on its demos
    with its hyper-parameters set by ``options`` (``field=value``, ``method_arguments``)."""
    arguments = check_method_options(name, options)
    if name == "hdb":
        return HDBMethod(recognition=recognition).use(db)
    return make_method(name, **arguments).fit(db.demonstrations())


def check_method_options(name: str, options: Sequence[str]) -> dict[str, object]:
    """The method's arguments from ``options`` (``ValueError`` says what is wrong, an unknown method too).

    HDB answers from the model's own tree with the recognition settings given apart (the nodes'
    ``window``, ``cut_off`` ...), so it takes no options here.
    """
    if name == "hdb" and any(o.strip() for o in options):
        raise ValueError(
            "method hdb takes no method_options: it searches the model's tree with the window, start_level, "
            "cut_off, transition_weight and solver parameters"
        )
    return method_arguments(name, options)


def check_window(window: int, longest: int, period: float) -> None:
    """Refuse a window longer than the model's longest demonstration, ``longest`` states of ``period``
    seconds (``SearchConfigError``).

    Such a window holds more than any demonstrated movement, and no window of the demonstrations is
    that long: the cost scale could not be calibrated (it was 1, silently: ``max_cost`` meant
    nothing). Every method waits for the window to fill, ``window`` states of poses without a gap,
    and HDB's update time grows with it: on GShape:JShape (5.9 ms period, demonstrations of 794 to
    1142 states) 0.2 ms an update at window 4, 19 ms at 100, 250 ms at 1142; ``window:=100000``
    answered after ten minutes of poses, 13 s an update. The bound is the model's, not a fixed
    number: what is too long depends on its period and its demonstrations.
    """
    if window > longest:
        raise SearchConfigError(
            f"window {window} is longer than the model's longest demonstration, {longest} states "
            f"({longest * period:.3g} s): no demonstrated movement fills it, so no recognition cost can be "
            f"calibrated on them; the window takes at most {longest}"
        )


@dataclass(frozen=True)
class LiveModel:
    """What the live loop needs of a model: the fitted method, its period, axes, joints and window."""

    method: Method
    period: float
    human_axes: tuple[str, ...]
    joint_names: tuple[str, ...]
    window: int
    start_robot_state: np.ndarray  # (2 J,) mean first robot state of the training demos
    label: str = ""
    frame_id: str = ""  # the frame of the human poses the model was built from ("" unknown: any)
    scaler_mean: np.ndarray | None = None  # (d_h,) to standardise states for the novelty measure
    scaler_scale: np.ndarray | None = None
    node_means: np.ndarray | None = None  # (K, d_h) standardised means of the deepest level's nodes
    cost_scale: float = 1.0  # the raw cost per state the demonstrations themselves reach (its 99th percentile)
    level_sizes: tuple[int, ...] = ()  # nodes per tree level: what a new search configuration must fit
    longest_demonstration: int = 0  # states: the longest window the model takes (``check_window``)

    @classmethod
    def of(
        cls,
        db: HierarchicalDatabase,
        method: str,
        recognition: RecognitionConfig,
        label: str = "",
        options: Sequence[str] = (),
    ) -> LiveModel:
        longest = int(np.diff(db.offsets).max())
        check_window(recognition.window, longest, db.t_D)  # before HDB's check of it: K^window took 2 s at 1e8
        starts = db.robot[db.offsets[:-1]]
        model = cls(
            method=method_for(db, method, recognition, options),
            period=db.t_D,
            human_axes=tuple(db.human_axes),
            joint_names=tuple(db.joint_names),
            window=recognition.window,
            start_robot_state=starts.mean(axis=0),
            label=label,
            frame_id=getattr(db, "human_frame", ""),
            scaler_mean=db.scaler.mean,
            scaler_scale=db.scaler.scale,
            node_means=db.levels[-1].human_mean_std,
            level_sizes=tuple(level.size for level in db.levels),
            longest_demonstration=longest,
        )
        return replace(model, cost_scale=model.calibrate(db.demonstrations()))

    def cost_per_state(self, prediction: Prediction, recent_states: np.ndarray) -> float:
        """The recognition cost per window state, in units of what the demonstrations reach (``cost_scale``).

        1 is the 99th percentile of the cost of windows of the training demonstrations streamed as
        poses, so a threshold means the same on any data set (a cost per state in standardised
        units does not: on the 3-D handovers most in-distribution windows cost more than on LASA).
        """
        return self._raw_cost(prediction.cost, recent_states) / self.cost_scale

    def _raw_cost(self, method_cost: float | None, recent_states: np.ndarray) -> float:
        """The method's own cost over the window length where it reports one (HDB: ``C(s)``), else the
        mean distance of the recent raw states ``(n, d_h)`` to the nearest deepest-level node mean,
        in standardised units."""
        if method_cost is not None:
            return float(method_cost) / max(self.window, 1)
        if self.node_means is None or len(recent_states) == 0:
            return 0.0
        z = (np.asarray(recent_states) - self.scaler_mean) / self.scaler_scale
        distances = np.linalg.norm(z[:, None, :] - self.node_means[None, :, :], axis=2)
        return float(np.mean(distances.min(axis=1)))

    def calibrate(self, demos: list[Demonstration], windows: int = CALIBRATION_WINDOWS) -> float:
        """The 99th percentile of the raw cost per state over ``windows`` windows of ``demos``.

        Each demonstration's positions go through a ``HumanStream`` as live poses would (causal
        velocities, not the model's central differences), the windows spread evenly over them.
        """
        states = []
        for demo in demos:
            stream = HumanStream(self.period, len(self.human_axes))
            pushed = [stream.push(k * self.period, p).states for k, p in enumerate(demo.human_positions)]
            states.append(np.concatenate([s for s in pushed if len(s)]))
        ends = [(d, k) for d, run in enumerate(states) for k in range(self.window, len(run) + 1)]
        picked = [ends[i] for i in np.linspace(0, len(ends) - 1, min(windows, len(ends))).astype(int)]
        costs = []
        reports_cost = True  # until the first prediction says otherwise: then no method call is needed
        for d, k in picked:
            cancel.check("calibrating the model's cost scale")  # hdb's fit checks nothing: this is its long part
            window, method_cost = states[d][k - self.window : k], None
            if reports_cost:
                self.method.reset()
                for state in window:
                    self.method.observe(state)
                try:
                    method_cost = self.method.predict(demos[d].robot[min(k - 1, len(demos[d]) - 1)]).cost
                except (RuntimeError, ValueError):  # a window the method refuses (live: a failed update)
                    continue
                reports_cost = method_cost is not None
            costs.append(self._raw_cost(method_cost, window))
        self.method.reset()
        scale = float(np.percentile(costs, 99)) if costs else 1.0
        return scale if np.isfinite(scale) and scale > 0 else 1.0


@dataclass(frozen=True, eq=False)
class LiveUpdate:
    """The prediction made after one sample, with how many states that sample added."""

    stamp_ns: int
    prediction: Prediction
    states: int
    restarted: bool


@dataclass(frozen=True)
class Observation:
    """What one sample did: states added, whether a gap restarted the window (``jumped``: the stamps
    jumped backwards, a new clock), whether it is a window update, and its step from the previous stamp (s)."""

    stamp_ns: int
    states: int
    restarted: bool
    update: bool
    jumped: bool = False
    gap: float = 0.0


class LiveRecognition:
    """Feeds samples through ``HumanStream`` into the model's method; answers once per window update."""

    def __init__(self, model: LiveModel, max_pose_gap: float = MAX_POSE_GAP, history: float = 1.0) -> None:
        self.max_pose_gap, self.history = float(max_pose_gap), float(history)
        self._samples: deque[tuple[int, np.ndarray]] = deque(maxlen=HISTORY_SAMPLES)
        self._origin: int | None = None  # stamps go to the stream in seconds from here (float precision)
        self.updates = 0  # window updates observed
        self.restarts = 0  # gaps that restarted the window
        self.clock_jumps = 0  # of them, stamps jumping backwards by more than the gap bound
        self.restarts_in_a_row = 0  # restarts since the last window update (poses too far apart: no answers)
        self.last_gap = 0.0  # the step (s) before the newest restart
        self._install(model)

    @property
    def model(self) -> LiveModel:
        return self._model

    @property
    def ready(self) -> bool:
        """The window is full: the next state gives an update."""
        return self._filled >= self._model.window

    def _install(self, model: LiveModel) -> None:
        self._model = model
        self._stream = HumanStream(model.period, len(model.human_axes), self.max_pose_gap)
        self._recent: deque[np.ndarray] = deque(maxlen=max(model.window, 1))
        self._restart_window()

    @property
    def gap_bound(self) -> float:
        """The longest step between pose stamps bridged (s): ``max_pose_gap``, at least the model's period."""
        return self._stream.gap_bound

    @property
    def recent_states(self) -> np.ndarray:
        """The last ``window`` raw human states observed ``(n, d_h)``, oldest first."""
        return np.array(self._recent)

    def _seconds(self, stamp_ns: int) -> float:
        if self._origin is None:
            self._origin = stamp_ns
        return (stamp_ns - self._origin) / NS

    def _feed(self, stamp_ns: int, position: np.ndarray) -> StreamUpdate:
        """The sample's states into the method; ``StreamError`` if the stream or the method refuses it.

        The method refuses a finite state too far off to compare (its squared distance overflows)
        only once the stream has made it, so the sample goes to a copy of the stream, kept only if
        every state is taken: taken, the refused pose would have made the next poses' velocities
        overflow too. A window holding part of the refused sample, or restarted by its gap, starts over.
        """
        stream = copy.copy(self._stream)  # push replaces the stream's arrays, never writes into them
        update = stream.push(self._seconds(stamp_ns), position)
        if update.restarted:
            self._restart_window()
        for taken, state in enumerate(update.states):
            try:
                self._model.method.observe(state)
            except ValueError as error:
                if taken:  # a window restarted by the sample's gap is empty already
                    self._restart_window()
                raise StreamError(f"the method refuses the human state: {error}", "by method") from error
            self._recent.append(state)
        self._stream = stream
        if update.jumped:
            self._samples.clear()  # on the old clock: never replayed, and the horizon would never drop them
        self._filled += len(update.states)
        return update

    def _restart_window(self) -> None:
        self._filled = 0
        self._recent.clear()
        self._model.method.reset()

    def observe(self, stamp_ns: int, position: np.ndarray) -> Observation:
        """Take one sample (integer nanoseconds, ``(len(axes),)``) into the stream and the method's window.

        Raises ``StreamError`` for a sample the stream cannot take (the stream is left as it was).
        """
        position = np.asarray(position, dtype=float)
        if position.shape != (len(self._model.human_axes),):
            raise StreamError(
                f"position has shape {position.shape}, expected ({len(self._model.human_axes)},)", "shape"
            )
        fed = self._feed(int(stamp_ns), position)
        self._remember(int(stamp_ns), position)
        added = len(fed.states)
        update = added > 0 and self.ready
        self.updates += int(update)
        self.restarts += int(fed.restarted)
        self.clock_jumps += int(fed.jumped)
        if fed.restarted:
            self.restarts_in_a_row += 1
            self.last_gap = fed.gap
        if update:
            self.restarts_in_a_row = 0
        return Observation(int(stamp_ns), added, fed.restarted, update, fed.jumped, fed.gap)

    def predict(self, robot_state: np.ndarray | None = None) -> Prediction:
        """The method's answer for the window as it is now (after the newest observed update)."""
        state = self._model.start_robot_state if robot_state is None else robot_state
        return self._model.method.predict(state)

    def push(self, stamp_ns: int, position: np.ndarray, robot_state: np.ndarray | None = None) -> LiveUpdate | None:
        """``observe`` one sample, then ``predict`` if it was a window update (the prediction, else None)."""
        observation = self.observe(stamp_ns, position)
        if not observation.update:
            return None
        return LiveUpdate(
            stamp_ns=observation.stamp_ns,
            prediction=self.predict(robot_state),
            states=observation.states,
            restarted=observation.restarted,
        )

    def _remember(self, stamp_ns: int, position: np.ndarray) -> None:
        """Keep the sample for a swap to replay, unless it repeats the last one's stamp (it adds no
        instant, and a source repeating one stamp would otherwise fill the history forever)."""
        if self._samples and self._samples[-1][0] == stamp_ns:
            return
        self._samples.append((stamp_ns, position))
        horizon = max(self.history, (self._model.window + 3) * self._model.period)
        while self._samples and stamp_ns - self._samples[0][0] > horizon * NS:
            self._samples.popleft()

    def swap(self, model: LiveModel) -> int:
        """Switch to ``model`` between updates, replaying the recent samples; returns the states replayed.

        Positions read for other axes or in another frame mean other things to the new model (x, y
        replayed as x, z): then nothing is replayed, and its window fills from the next samples."""
        same_reading = (model.human_axes, model.frame_id) == (self._model.human_axes, self._model.frame_id)
        samples = list(self._samples) if same_reading else []
        self._install(model)
        self._samples.clear()
        replayed = 0
        for stamp_ns, position in samples:
            try:
                replayed += len(self._feed(stamp_ns, position).states)
            except StreamError:
                continue  # a pose the new model's method refuses, as it would refuse it live
            self._remember(stamp_ns, position)
        return replayed


@dataclass(frozen=True)
class Confidence:
    """One answer judged: its cost per state, whether it may be sent, and whether confidence was just lost."""

    cost: float
    confident: bool
    lost: bool  # the first low-confidence answer after confident ones (a hold is sent once)


class ConfidenceGate:
    """Withholds answers whose recognition cost per window state exceeds ``max_cost`` (0 or inf: off).

    A person far from every demonstration gives a path no demonstration supports: the robot should
    hold, not follow it. Counts what it withheld and remembers the newest cost for diagnostics.

    With hysteresis: once an answer is withheld, answers are confident again only at a cost of at
    most ``regain`` times ``max_cost``. A cost hovering at ``max_cost`` would otherwise flip the
    gate every update, and every flip sends a hold and resumes the robot.
    """

    def __init__(self, max_cost: float, regain: float = REGAIN) -> None:
        if not (max_cost >= 0):
            raise ValueError(f"max_cost must be non-negative (0: off), got {max_cost}")
        if not (0 < regain <= 1):
            raise ValueError(f"regain must be in (0, 1] (a share of max_cost), got {regain}")
        self.max_cost, self.regain = float(max_cost), float(regain)
        self.low = False
        self.withheld = 0
        self.last_cost = float("nan")

    @property
    def threshold(self) -> float:
        """The highest cost judged confident now: ``max_cost``, or ``regain * max_cost`` once confidence is lost."""
        return self.max_cost * (self.regain if self.low else 1.0)

    def judge(self, model: LiveModel, prediction: Prediction, recent_states: np.ndarray) -> Confidence:
        cost = model.cost_per_state(prediction, recent_states)
        self.last_cost = cost
        confident = self.max_cost == 0 or not np.isfinite(self.max_cost) or cost <= self.threshold
        confident = confident and bool(np.isfinite(cost))
        lost = not confident and not self.low
        self.low = not confident
        self.withheld += int(not confident)
        return Confidence(cost, confident, lost)

    def reset(self) -> None:
        """A new movement (a gap restarted the window): the next low answer sends a hold again."""
        self.low = False


def expected_updates(
    stamps_ns: np.ndarray, period: float, window: int, max_pose_gap: float = MAX_POSE_GAP
) -> np.ndarray:
    """Which samples (by stamp) are window updates, as ``LiveRecognition`` counts them ``(N,)`` bool:
    a sample stamped slightly before the one before it is skipped, as the live worker skips it."""
    stream = HumanStream(period, 1, max_pose_gap)
    origin = int(stamps_ns[0]) if len(stamps_ns) else 0
    filled, result = 0, np.zeros(len(stamps_ns), dtype=bool)
    for i, stamp in enumerate(np.asarray(stamps_ns, dtype=np.int64).tolist()):
        try:
            update = stream.push((stamp - origin) / NS, np.zeros(1))
        except StreamError:
            continue
        if update.restarted:
            filled = 0
        filled += len(update.states)
        result[i] = len(update.states) > 0 and filled >= window
    return result
