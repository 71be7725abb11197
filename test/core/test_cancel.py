"""A long fit stops from another thread at its next ``cancel.check``; outside ``cancellable`` nothing changes."""

import threading

import numpy as np
import pytest

from hdb_collab.core import cancel
from hdb_collab.core.cancel import Cancelled, cancellable
from hdb_collab.core.tracking import HDBTrackMethod
from hdb_collab.datasets import load_pair


@pytest.fixture(scope="module")
def demos():
    return load_pair("GShape:JShape")[:6]


def test_check_does_nothing_outside_a_cancellable_block_or_while_its_stop_is_false():
    cancel.check("nothing")
    with cancellable(lambda: False):
        cancel.check("nothing")
    with cancellable(None):
        cancel.check("nothing")


def test_a_fit_stops_at_the_first_check_once_its_stop_is_true_and_blocks_nest(demos):
    calls = []

    def stop_at_the_fifth_check():
        calls.append(None)
        return len(calls) >= 5

    with cancellable(stop_at_the_fifth_check), pytest.raises(Cancelled, match="fitting hdb_track's noise levels"):
        HDBTrackMethod().fit(demos)
    assert len(calls) == 5  # no further step of the fit was made
    with cancellable(lambda: True):
        with cancellable(lambda: False):
            cancel.check("inner")  # the inner block's stop applies within it
        with pytest.raises(Cancelled, match="outer stopped"):
            cancel.check("outer")
    cancel.check("after")  # and none applies after the blocks


def test_a_fit_inside_a_block_whose_stop_stays_false_is_the_fit_outside(demos):
    plain = HDBTrackMethod().fit(demos)
    with cancellable(lambda: False):
        guarded = HDBTrackMethod().fit(demos)
    assert np.array_equal(plain._robot_noise, guarded._robot_noise)
    assert np.array_equal(plain._current_noise, guarded._current_noise)


def test_another_threads_stop_does_not_reach_this_one(demos):
    """Each thread has its own block: the recogniser's loader thread is stopped, not the caller."""
    inside, outside = threading.Event(), threading.Event()

    def blocked():
        with cancellable(lambda: True):
            inside.set()
            outside.wait(10)

    thread = threading.Thread(target=blocked)
    thread.start()
    inside.wait(10)
    try:
        cancel.check("this thread")
    finally:
        outside.set()
        thread.join()
