"""The live front end: timestamped human positions resampled onto the database period.

A tracker does not deliver poses at ``t_D``; the window must be spaced ``t_D`` apart
(DESIGN.md 3). Positions are interpolated linearly at grid instants ``t_0 + j t_D`` and turned
into state vectors with backward-difference velocities (no look-ahead, so no added latency; the
first state takes the forward difference, as ``np.gradient`` does at the start of a
demonstration). A gap longer than ``max_pose_gap`` seconds restarts the stream instead of bridging
it; so does a stamp that jumps back by more than that (a tracker restart, a looped bag, a sim-time
reset: a new clock, not a late sample), while a smaller step back is a reordering and refused.

The bound is in seconds, not model periods: how long a stretch a straight line may bridge is a
property of human movement, not of the model's sampling, so one default serves a 5.9 ms and a
10 ms model and a 10-30 Hz camera tracker alike. It is never less than one period: a tracker at the
model's own rate is never cut off.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAX_POSE_GAP = 0.15  # seconds: the default bound on a gap that is bridged (a 10 Hz tracker, with jitter)


class StreamError(ValueError):
    """A sample the stream cannot take; ``kind`` names why in a word a counter can be keyed on
    (``"shape"``, ``"NaN or infinite"``, ``"backwards"``, ``"by method"``)."""

    def __init__(self, message: str, kind: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass
class StreamUpdate:
    """States on the grid produced by one sample; ``restarted`` when a gap reset the stream first
    (``jumped`` too when the gap was the stamps jumping backwards); ``gap`` the step from the previous
    stamp in seconds (negative: backwards; 0 for the first sample)."""

    states: list[np.ndarray] = field(default_factory=list)
    restarted: bool = False
    times: list[float] = field(default_factory=list)
    jumped: bool = False
    gap: float = 0.0


class HumanStream:
    """Resamples ``(stamp, position)`` samples to state vectors ``[p_1, v_1, ...]`` every ``period``."""

    def __init__(self, period: float, n_axes: int, max_pose_gap: float = MAX_POSE_GAP) -> None:
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period must be positive, got {period}")
        check_max_pose_gap(max_pose_gap)
        self.period, self.n_axes, self.max_pose_gap = float(period), int(n_axes), float(max_pose_gap)
        self.reset()

    @property
    def gap_bound(self) -> float:
        """The longest step between stamps bridged, either way, in seconds: ``max_pose_gap``, at least a period."""
        return max(self.max_pose_gap, self.period)

    def reset(self) -> None:
        self._start: float | None = None  # stamp of grid instant 0
        self._last_stamp: float | None = None
        self._last_position: np.ndarray | None = None
        self._emitted = 0  # grid instants turned into states
        self._grid_position: np.ndarray | None = None  # position at the newest grid instant

    @property
    def started(self) -> bool:
        return self._start is not None

    def push(self, stamp: float, position: np.ndarray) -> StreamUpdate:
        """Take one sample; returns the grid states it completes (oldest first)."""
        position = np.asarray(position, dtype=float)
        if position.shape != (self.n_axes,):
            raise StreamError(f"position has shape {position.shape}, expected ({self.n_axes},)", "shape")
        if not (np.isfinite(stamp) and np.all(np.isfinite(position))):
            raise StreamError("sample contains NaN or infinite values", "NaN or infinite")
        update = StreamUpdate()
        if self._last_stamp is not None:
            step = stamp - self._last_stamp
            if -self.gap_bound <= step < 0:
                earlier = f"stamp {stamp:.6f} is earlier than the previous one {self._last_stamp:.6f}"
                raise StreamError(earlier, "backwards")
            if step == 0:
                return update  # a repeated stamp carries no new instant
            update.gap = step
            if abs(step) > self.gap_bound:
                self.reset()
                update.restarted, update.jumped = True, step < 0
        if self._start is None:
            self._start, self._last_stamp, self._last_position = stamp, stamp, position
            self._grid_position = position
            return update
        t0, p0 = self._last_stamp, self._last_position
        # Grid instants in (t0, stamp]: index j has time start + j * period.
        first = self._emitted + 1
        # Tolerance in periods: ROS stamps are whole nanoseconds, so a sample meant for grid instant j
        # can land up to half a nanosecond (1e-7 periods at 5 ms) before it.
        last = int(np.floor((stamp - self._start) / self.period + 1e-6))
        for j in range(first, last + 1):
            t = self._start + j * self.period
            p = p0 + (position - p0) * ((t - t0) / (stamp - t0))
            velocity = (p - self._grid_position) / self.period
            if self._emitted == 0:
                update.states.append(_state(self._grid_position, velocity))
                update.times.append(self._start)
            update.states.append(_state(p, velocity))
            update.times.append(t)
            self._grid_position = p
            self._emitted = j
        self._last_stamp, self._last_position = stamp, position
        return update


def check_max_pose_gap(max_pose_gap: float) -> None:
    if not (np.isfinite(max_pose_gap) and max_pose_gap > 0):
        raise ValueError(f"max_pose_gap must be positive and finite (seconds), got {max_pose_gap}")


def _state(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    state = np.empty(2 * position.shape[0])
    state[0::2], state[1::2] = position, velocity
    return state
