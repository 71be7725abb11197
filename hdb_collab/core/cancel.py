"""Stopping a long computation from another thread: a node shutting down while its loader fits a model.

The code that runs long (a fit over many demonstrations) calls ``check`` now and then; whoever runs
it and may need to stop it runs it inside ``cancellable(stop)``. ``check`` raises ``Cancelled`` once
``stop()`` is true, and does nothing outside such a block, so the methods keep their interface and
an evaluation or a test never pays for it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

Stop = Callable[[], bool]  # True once the computation should end

_stop: ContextVar[Stop | None] = ContextVar("hdb_collab_stop", default=None)


class Cancelled(Exception):
    """A computation was stopped before it ended; nothing it made is returned."""


@contextmanager
def cancellable(stop: Stop | None) -> Iterator[None]:
    """Within the block (in this thread), ``check`` raises ``Cancelled`` once ``stop()`` is true."""
    token = _stop.set(stop)
    try:
        yield
    finally:
        _stop.reset(token)


def check(what: str) -> None:
    """Raise ``Cancelled`` (naming ``what``) if the enclosing ``cancellable`` block's stop is true."""
    stop = _stop.get()
    if stop is not None and stop():
        raise Cancelled(f"{what} stopped")
