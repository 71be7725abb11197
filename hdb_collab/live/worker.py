"""Newest wins: every pose observed, a prediction only for the newest window update.

Poses arrive faster than predictions can be made when the machine is busy (a 1 kHz tracker, a
starved CPU). Processing them one by one in arrival order makes the latency grow without bound:
each answer is for a pose older than the last. Here the subscription only appends the pose to a
bounded ``PoseInbox`` (never blocks, never predicts); a ``RecognitionWorker`` thread takes
*everything* queued at once, observes every sample into the stream (the window and its
velocities need them all), and predicts once, for the newest window update of the batch. The
older updates of a batch are *superseded*: counted, not answered. When the worker keeps up, every
batch holds one pose and every update is answered, as before.

Model swaps and parameter changes are applied by the worker between batches (``before_batch``),
so a swap can never happen in the middle of an update. Nothing here imports ROS.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hdb_collab.core.methods import Prediction
from hdb_collab.core.stream import StreamError
from hdb_collab.live.recognition import LiveRecognition

INBOX_CAPACITY = 5000  # samples (5 s at 1 kHz): only a worker starved for seconds fills it


@dataclass(frozen=True)
class Sample:
    """One human pose as the subscription saw it."""

    stamp_ns: int
    position: np.ndarray
    frame_id: str = ""
    arrived_ns: int = 0  # arrival in the node, on the monotonic clock (for the queue wait)
    axes: tuple[str, ...] = ()  # the axes ``position`` was read as (the model's at arrival; () unknown)


class PoseInbox:
    """A bounded FIFO from the subscription callback (any thread) to the worker; put never blocks.

    When full, the oldest sample is dropped and counted in ``overflowed``: bounded memory wins over
    observing a stream the machine cannot even read.
    """

    def __init__(self, capacity: int = INBOX_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"inbox capacity must be at least 1, got {capacity}")
        self.capacity = int(capacity)
        self._queue: deque[Sample] = deque()
        self._ready = threading.Condition()
        self.received = 0
        self.overflowed = 0
        self.largest = 0  # the deepest the queue has been

    def put(self, sample: Sample) -> None:
        with self._ready:
            if len(self._queue) >= self.capacity:
                self._queue.popleft()
                self.overflowed += 1
            self._queue.append(sample)
            self.received += 1
            self.largest = max(self.largest, len(self._queue))
            self._ready.notify()

    def take_all(self, timeout: float) -> list[Sample]:
        """Everything queued, oldest first; waits up to ``timeout`` seconds for the first sample."""
        with self._ready:
            if not self._queue:
                self._ready.wait(timeout)
            samples = list(self._queue)
            self._queue.clear()
        return samples

    def __len__(self) -> int:
        return len(self._queue)

    def wake(self) -> None:
        with self._ready:
            self._ready.notify_all()


@dataclass
class Batch:
    """What one batch did: the prediction for its newest update (if any) and what it counted."""

    samples: int = 0
    updates: int = 0  # window updates observed in the batch
    superseded: int = 0  # updates not predicted: a newer one, or a gap that restarted the window, followed
    restarted: int = 0  # gaps that restarted the window
    clock_jumps: list[float] = field(default_factory=list)  # of them, stamps jumping backwards: by how much (s)
    rejected: list[tuple[Sample, StreamError]] = field(default_factory=list)  # samples refused, with why
    newest: Sample | None = None  # the sample of the newest update
    prediction: Prediction | None = None
    error: str | None = None  # the prediction failed (the reason)
    started_ns: int = 0  # when the worker began the batch (monotonic clock)
    seconds: float = 0.0  # time spent on the batch


def process_batch(
    live: LiveRecognition, samples: list[Sample], robot_state: Callable[[], np.ndarray | None], frame: str = ""
) -> Batch:
    """Observe every sample, then predict once for the newest window update among them.

    ``frame``: the frame the poses must be in now ("" any). A sample was checked against the frame
    expected when it arrived; one queued before a swap to a model of another frame (or a change of
    the frame expected) is refused, as one read for other axes is: the window is the new model's.
    """
    started = time.perf_counter()
    batch = Batch(samples=len(samples), started_ns=time.monotonic_ns())
    pending = 0  # updates of the current window not answered yet
    for sample in samples:
        if sample.axes and sample.axes != live.model.human_axes:  # queued before a swap to other axes
            read_as = f"read as {list(sample.axes)} for the model before, the model in use reads"
            batch.rejected.append((sample, StreamError(f"{read_as} {list(live.model.human_axes)}", "other axes")))
            continue
        if frame and sample.frame_id != frame:  # queued before a swap to another frame
            taken = f"frame_id {sample.frame_id!r}, taken for the frame before, the frame now expected is {frame!r}"
            batch.rejected.append((sample, StreamError(taken, "other frame")))
            continue
        try:
            observation = live.observe(sample.stamp_ns, sample.position)
        except StreamError as error:
            batch.rejected.append((sample, error))
            continue
        if observation.restarted:  # a gap ended the window: its updates can no longer be answered
            batch.restarted += 1
            if observation.jumped:
                batch.clock_jumps.append(-observation.gap)
            batch.superseded += pending
            pending, batch.newest = 0, None
        if observation.update:
            batch.updates += 1
            pending += 1
            batch.newest = sample
    if batch.newest is not None:
        batch.superseded += pending - 1
        try:
            batch.prediction = live.predict(robot_state())
        except (RuntimeError, ValueError) as error:  # RecognitionError, a method refusing the window
            batch.error = str(error)
        except Exception as error:  # noqa: BLE001 - a method's bug (IndexError, MemoryError): a failed update too
            batch.error = f"{type(error).__name__}: {error}"
    batch.seconds = time.perf_counter() - started
    return batch


class SurvivingThread:
    """A daemon thread calling ``step()`` until stopped, surviving any exception a step raises (one bad
    input must not end a node's processing), counting them, keeping the last ten and handing each to
    ``on_failure`` at once: kept silently, a bug showed only in the log at shutdown."""

    def __init__(self, name: str, wake: Callable[[], None], on_failure: Callable[[str], None] | None = None) -> None:
        self._stop = threading.Event()
        self._wake = wake
        self._on_failure = on_failure or logging.getLogger(f"{__name__}.{name}").error
        self.failures: list[str] = []  # the last ten exceptions the loop survived (a bug, not bad input), newest last
        self.failed = 0  # all of them
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> SurvivingThread:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._wake()
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def survived(self) -> str:
        """What the loop survived, for a status line ("" for nothing)."""
        return f"survived {self.failed} exceptions, the newest {self.failures[-1]}" if self.failed else ""

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.step()
            except Exception as error:  # noqa: BLE001 - the worker must outlive any one bad input
                failure = f"{type(error).__name__}: {error}"
                self.failures, self.failed = [*self.failures[-9:], failure], self.failed + 1
                self._on_failure(failure)
                self._stop.wait(0.01)  # a fault that repeats must not spin the CPU

    def step(self) -> object:
        raise NotImplementedError


class RecognitionWorker(SurvivingThread):
    """The thread that drains the inbox into ``live`` batch by batch (see the module docstring).

    ``live()`` gives the current ``LiveRecognition`` (None: no model yet; samples are then
    discarded and counted), ``before_batch()`` runs first in every round (swap a loaded model in),
    ``robot_state()`` gives the robot's state for the prediction, ``frame()`` the frame the poses
    must be in after ``before_batch`` ("" any; ``process_batch``) and ``on_batch(batch)`` gets every
    batch that observed something.
    """

    def __init__(
        self,
        inbox: PoseInbox,
        live: Callable[[], LiveRecognition | None],
        robot_state: Callable[[], np.ndarray | None],
        on_batch: Callable[[Batch], None],
        before_batch: Callable[[], None] = lambda: None,
        idle: float = 0.05,
        on_failure: Callable[[str], None] | None = None,
        frame: Callable[[], str] = lambda: "",
    ) -> None:
        super().__init__("recognition_worker", inbox.wake, on_failure)
        self.inbox, self._live, self._robot_state, self._frame = inbox, live, robot_state, frame
        self._on_batch, self._before_batch, self.idle = on_batch, before_batch, idle
        self.batches = 0
        self.busy = 0.0  # seconds spent processing batches
        self.without_model = 0  # samples that arrived while no model was loaded

    def step(self) -> Batch | None:
        """One round: apply what waits (``before_batch``), take every queued sample, process them."""
        self._before_batch()
        samples = self.inbox.take_all(self.idle)
        if not samples:
            return None
        live = self._live()
        if live is None:
            self.without_model += len(samples)
            return None
        batch = process_batch(live, samples, self._robot_state, self._frame())
        self.batches += 1
        self.busy += batch.seconds
        self._on_batch(batch)
        return batch


class LatestSlot:
    """Holds the newest item only: ``put`` replaces one not yet taken (counted in ``superseded``).

    For a consumer that only ever needs the newest input (the synthesiser needs the newest path:
    an older one answers a pose the person has moved on from).
    """

    def __init__(self) -> None:
        self._item: object | None = None
        self._put_ns = 0
        self._ready = threading.Condition()
        self.received = 0
        self.superseded = 0
        self.waited = 0.0  # seconds the item last taken waited in the slot

    def put(self, item: object) -> None:
        with self._ready:
            if self._item is not None:
                self.superseded += 1
            self._item, self._put_ns = item, time.monotonic_ns()
            self.received += 1
            self._ready.notify()

    def take(self, timeout: float) -> object | None:
        """The newest item (and empty the slot); waits up to ``timeout`` seconds for one."""
        with self._ready:
            if self._item is None:
                self._ready.wait(timeout)
            item, self._item = self._item, None
            if item is not None:
                self.waited = (time.monotonic_ns() - self._put_ns) / 1e9
        return item

    def wake(self) -> None:
        with self._ready:
            self._ready.notify_all()


class LatestWorker(SurvivingThread):
    """A thread that hands the newest item of a ``LatestSlot`` to ``handle``, at most one per ``min_period()``."""

    def __init__(
        self,
        slot: LatestSlot,
        handle: Callable[[object], None],
        min_period: Callable[[], float] = lambda: 0.0,
        idle: float = 0.05,
        on_failure: Callable[[str], None] | None = None,
    ) -> None:
        super().__init__("latest_worker", self.wake, on_failure)
        self.slot, self._handle, self._min_period, self.idle = slot, handle, min_period, idle
        self._changed = threading.Condition()
        self._last = -np.inf
        self.handled = 0

    def wake(self) -> None:
        """Re-read ``min_period()`` now (it changed, or the worker stops): a wait on the old one
        (600 s, say) would outlast it."""
        with self._changed:
            self._changed.notify_all()
        self.slot.wake()

    def step(self) -> bool:
        """Wait out ``min_period`` since the last one, then handle the newest item; False if none came."""
        with self._changed:
            while not self._stop.is_set() and (wait := self._last + self._min_period() - time.monotonic()) > 0:
                self._changed.wait(wait)
        item = self.slot.take(self.idle)
        if item is None:
            return False
        self._last = time.monotonic()
        self._handle(item)
        self.handled += 1
        return True
