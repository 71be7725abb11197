"""Stop signals: ``held_signals`` holds a stop back until its block ends, whatever thread takes it."""

import os
import signal
import threading
import time

import pytest

from hdb_collab.core.stop_signals import Interrupted, held_signals, stop_on_signals


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_taken_by_another_thread_waits_for_the_end_of_held_signals(signum):
    """A blocked mask held it in this thread only: the kernel gave the signal to another thread (numpy's
    OpenBLAS threads in every process of ours), and the handler raised in the main thread inside the block."""
    done = threading.Event()
    other = threading.Thread(target=done.wait)  # a thread that does not block the signal
    other.start()
    reached = []
    try:
        with stop_on_signals() as requested, pytest.raises(Interrupted) as stopped:
            with requested.raising(Interrupted):
                with held_signals():
                    os.kill(os.getpid(), signum)
                    until = time.monotonic() + 0.2
                    while time.monotonic() < until:  # bytecodes: a handler that runs does so in here
                        pass
                    reached.append(True)
    finally:
        done.set()
        other.join()
    assert reached == [True] and stopped.value.signum == signum


def test_no_stop_signal_in_held_signals_sends_none_after():
    with stop_on_signals() as requested:
        with held_signals():
            pass
        assert not requested.is_set()
