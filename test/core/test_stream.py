import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdb_collab.core.stream import HumanStream, StreamError


def stream_all(stream, stamps, positions):
    states, times = [], []
    for t, p in zip(stamps, positions, strict=True):
        update = stream.push(t, p)
        states += update.states
        times += update.times
    return np.array(states), np.array(times)


def test_samples_on_the_grid_give_positions_and_backward_velocities():
    period = 0.01
    positions = np.stack([np.linspace(0, 1, 50) ** 2, np.sin(np.linspace(0, 3, 50))], axis=1)
    states, times = stream_all(HumanStream(period, 2), np.arange(50) * period, positions)
    assert states.shape == (50, 4)
    np.testing.assert_allclose(states[:, 0::2], positions)
    np.testing.assert_allclose(states[1:, 1::2], np.diff(positions, axis=0) / period)
    np.testing.assert_allclose(states[0, 1::2], (positions[1] - positions[0]) / period)
    np.testing.assert_allclose(times, np.arange(50) * period, atol=1e-12)


def test_irregular_stamps_are_resampled_on_the_period():
    period = 0.01
    rng = np.random.default_rng(1)
    stamps = np.cumsum(rng.uniform(0.002, 0.018, size=400))
    line = lambda t: np.stack([3 * t, -2 * t + 1], axis=-1)  # noqa: E731
    states, times = stream_all(HumanStream(period, 2, max_pose_gap=0.1), stamps, line(stamps))
    np.testing.assert_allclose(np.diff(times), period, atol=1e-9)
    np.testing.assert_allclose(states[:, 0::2], line(times), atol=1e-9)
    np.testing.assert_allclose(states[:, 1::2], [[3.0, -2.0]] * len(times), atol=1e-6)


def test_a_fast_tracker_yields_one_state_per_period():
    stream = HumanStream(0.01, 1)
    stamps = np.arange(0, 1.0, 0.002)
    states, _ = stream_all(stream, stamps, stamps[:, None])
    assert len(states) == int(np.floor(stamps[-1] / 0.01)) + 1


def test_gaps_restart_repeats_are_ignored_and_backwards_stamps_refused():
    stream = HumanStream(0.01, 1, max_pose_gap=0.03)
    for k in range(5):
        stream.push(k * 0.01, np.array([float(k)]))
    assert stream.push(0.04, np.array([9.0])).states == []
    with pytest.raises(StreamError, match="earlier"):
        stream.push(0.03, np.array([1.0]))
    update = stream.push(0.2, np.array([5.0]))
    assert update.restarted and update.states == []
    update = stream.push(0.21, np.array([6.0]))
    np.testing.assert_allclose(np.array(update.states)[:, 0], [5.0, 6.0])
    with pytest.raises(StreamError, match="NaN"):
        stream.push(0.22, np.array([np.nan]))
    with pytest.raises(StreamError, match="shape"):
        stream.push(0.22, np.zeros(2))


def test_nanosecond_stamps_on_the_period_give_one_state_each():
    """ROS stamps are whole nanoseconds: a sample rounded to just before its grid instant still lands on it."""
    period = 0.00591251759479233
    stamps = np.round(np.arange(500) * period * 1e9) * 1e-9
    stream = HumanStream(period, 2)
    counts = [len(stream.push(t, np.zeros(2)).states) for t in stamps]
    assert counts[0] == 0  # the first sample only starts the stream
    assert counts[1] == 2 and set(counts[2:]) == {1}


def test_a_clock_jumping_back_restarts_the_stream_and_a_small_step_back_is_refused():
    """A tracker restart, a looped bag or a sim-time reset: the stream goes on from the new clock."""
    stream = HumanStream(0.01, 1, max_pose_gap=0.03)
    for k in range(50):
        stream.push(10 + k * 0.01, np.array([float(k)]))
    with pytest.raises(StreamError, match="earlier"):
        stream.push(10 + 0.49 - 0.03, np.array([0.0]))  # a reordering within the gap bound
    update = stream.push(10 + 0.49 - 60, np.array([0.0]))
    assert update.restarted and update.jumped and update.states == [] and update.gap == pytest.approx(-60)
    answered = [len(stream.push(10 - 60 + 0.49 + k * 0.01, np.array([float(k)])).states) for k in range(1, 100)]
    assert answered[0] == 2 and set(answered[1:]) == {1}  # every later sample on the new clock gives a state


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-0.2, 0.2, allow_nan=False), min_size=1, max_size=40))
def test_a_step_is_refused_exactly_when_it_goes_back_within_the_gap_bound(steps):
    """Relative to the newest sample taken: back by at most the bound is refused, further either way restarts."""
    stream = HumanStream(0.01, 1, max_pose_gap=0.05)
    bound, last = stream.gap_bound, 1.0
    stream.push(last, np.zeros(1))
    for step in steps:
        try:
            update = stream.push(last + step, np.zeros(1))
        except StreamError:
            assert -bound <= (last + step) - last < 0
            continue
        assert not (-bound <= (last + step) - last < 0)
        assert update.restarted == (abs((last + step) - last) > bound)
        assert update.jumped == (update.restarted and step < 0)
        last = last + step
