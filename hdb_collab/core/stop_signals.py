"""Stop signals (SIGINT, SIGTERM) for every process of ours, nodes and batch jobs alike.

A handler only records the signal (``StopRequest``, set within ``stop_on_signals``); the process acts
on it at a clean point, or, for a batch job's reading and computing, has it raise ``Interrupted``
where the main thread is (``StopRequest.raising``). ``held_signals`` defers them over a step that
must not be cut in two (a rename of two folders, forking worker processes). A batch job ended so
exits ``Interrupted.exit_code``: 128 + the signal's number, as a shell reports a command the signal
killed, so ``make``, CI and scripts see that it did not finish. ROS-free: the evaluation uses it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """A stop signal during a batch job's work. A ``BaseException``, as ``KeyboardInterrupt``: no
    ``except Exception`` on the way (a bag's decoding, say) takes it for a fault of the data."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopRequest:
    """A stop signal's record, set by its handler: a plain flag, since a handler must take no lock.

    ``threading.Event.set`` takes one, and a second signal landing while the handler held it ran
    the handler again inside it, which then waited for good on that lock (two signals 0-100 us
    apart hung 3 of 100 stops of a busy node). ``signum``: the first stop signal received.
    """

    def __init__(self) -> None:
        self._set = False
        self.signum: int | None = None
        self._raise: Callable[[int], BaseException] | None = None

    def set(self, signum: int | None = None) -> None:
        if self.signum is None:
            self.signum = signum
        self._set = True
        make, self._raise = self._raise, None  # raised once: a second signal only records
        if make is not None:
            raise make(self.signum)

    def is_set(self) -> bool:
        return self._set

    @contextmanager
    def raising(self, make: Callable[[int], BaseException]) -> Iterator[None]:
        """Inside, a stop signal raises ``make(signum)`` where the main thread is (one already
        received: at once), as Ctrl-C's ``KeyboardInterrupt`` does; outside, it is only recorded.

        For work that must end at once and holds nothing a stray exception could leave behind: a
        batch job's reading and computing (``hdb_builder``'s build; rclpy's log calls take no lock
        in Python), never around an executor's spin or a publish (see ``stop_on_signals``).
        """
        self._raise = make  # first, then the check: a signal in between is either seen or raises
        if self._set:
            self._raise = None
            raise make(self.signum)
        try:
            yield
        finally:
            self._raise = None


_active: list[StopRequest] = []  # the requests of the stop_on_signals contexts entered, innermost last


def stop_requested() -> bool:
    """Whether a stop signal came to the innermost ``stop_on_signals`` context (False outside any):
    for a node's start-up, which waits before ``spin`` can act on it (the recogniser's first model)."""
    return bool(_active) and _active[-1].is_set()


@contextmanager
def stop_on_signals() -> Iterator[StopRequest]:
    """While inside, SIGINT and SIGTERM set the request yielded; the handlers before come back after.

    rclpy's own handler lets a ``KeyboardInterrupt`` fire wherever the main thread is; inside
    rclpy's taking of a message it surfaces as "Unable to convert call argument" and the node
    exited with a traceback. Shutting the context down in the handler itself hung the node now and
    then (2 of 40 stops of a busy node): the handler runs between two bytecodes of the main thread,
    which can be inside ``Context.ok()`` holding the lock ``try_shutdown`` takes. So the handler
    only records the request, and the caller acts on it at a clean point.
    """
    requested = StopRequest()

    def stop(signum: int, frame: object) -> None:
        requested.set(signum)

    # Python lets the main thread alone set handlers; elsewhere (a test's thread) nothing is replaced.
    main = threading.current_thread() is threading.main_thread()
    replaced = {sig: signal.signal(sig, stop) for sig in STOP_SIGNALS} if main else {}
    _active.append(requested)
    try:
        yield requested
    finally:
        _active.remove(requested)
        for sig, handler in replaced.items():
            signal.signal(sig, handler)


@contextmanager
def held_signals() -> Iterator[None]:
    """SIGINT and SIGTERM only recorded over the block, and the first sent again after it, to the
    handlers before: for a step a stop must not cut in two (``StopRequest.raising`` raises wherever
    the main thread is).

    Not a signal mask: blocking them in this thread held nothing once the process had another thread
    that does not block them (any Python thread), since one sent to the process (Ctrl-C, ``kill``)
    is then taken by that thread and its Python handler runs in the main thread all the same; and a
    child started meanwhile kept the blocked mask across exec.
    """
    try:
        with stop_on_signals() as deferred:
            yield
    finally:
        if deferred.is_set():  # the handlers before are back: theirs to act on it
            signal.raise_signal(deferred.signum)
