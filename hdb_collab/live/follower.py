"""A minimal joint-trajectory follower, standing in for joint_trajectory_controller.

A new trajectory replaces the old one at once. It starts at its stamp (or on receipt when the
stamp is 0); before its first point the follower moves linearly from where it was on receipt,
between points it interpolates linearly, after the last point it holds it. Velocities are
interpolated from the points' velocities when given, else from the position slope.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdb_collab.live.controller import check_joint_trajectory


class FollowerError(ValueError):
    """A trajectory the follower rejects, as the controller would; the message says why."""


class TrajectoryFollower:
    """Holds the robot's joints and the newest trajectory; ``state(now)`` samples it."""

    def __init__(self, joint_names: Sequence[str], initial_positions: Sequence[float]) -> None:
        self.joint_names = tuple(joint_names)
        initial = np.asarray(initial_positions, dtype=float)
        if initial.shape != (len(self.joint_names),) or not np.all(np.isfinite(initial)):
            raise ValueError(
                f"initial positions {initial.tolist()} do not give one finite value per joint {list(self.joint_names)}"
            )
        self._hold = initial
        self._times: np.ndarray | None = None
        self._positions = self._velocities = None
        self._start = 0.0
        self.accepted = 0

    def accept(
        self,
        joint_names: Sequence[str],
        times: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray | None,
        stamp: float,
        now: float,
        field_lengths: np.ndarray | None = None,
    ) -> None:
        """Replace the current trajectory; times are from ``stamp`` (seconds; 0 means start at ``now``).

        ``field_lengths``: a received message's point fields as counted (``check_joint_trajectory``).
        """
        problems = check_joint_trajectory(
            joint_names,
            times,
            positions,
            velocities,
            controller_joints=self.joint_names,
            stamp=stamp,
            now=now,
            field_lengths=field_lengths,
        )
        if not problems and set(joint_names) != set(self.joint_names):
            problems.append(f"joints {list(joint_names)} are not all of {list(self.joint_names)}")
        if problems:
            raise FollowerError("; ".join(problems))
        order = list(joint_names)
        reorder = [order.index(name) for name in self.joint_names]
        current, _ = self.state(now)
        times = np.asarray(times, dtype=float)
        positions = np.asarray(positions, dtype=float)[:, reorder]
        if velocities is None:
            velocities = np.gradient(positions, times, axis=0) if len(times) > 1 else np.zeros_like(positions)
            velocities[-1] = 0.0
        else:
            velocities = np.asarray(velocities, dtype=float)[:, reorder]
        start = stamp if stamp != 0.0 else now
        # Before the first point: from where the robot is now, reached at the first point's time.
        if times[0] > now - start:
            times = np.concatenate([[now - start], times])
            positions = np.vstack([current, positions])
            velocities = np.vstack([np.zeros_like(current), velocities])
        self._times, self._positions, self._velocities, self._start = times, positions, velocities, start
        self.accepted += 1

    def state(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities ``(J,)`` at time ``now``."""
        if self._times is None:
            return self._hold.copy(), np.zeros_like(self._hold)
        t = now - self._start
        times = self._times
        if t >= times[-1]:
            return self._positions[-1].copy(), np.zeros_like(self._hold)
        if t <= times[0]:
            return self._positions[0].copy(), np.zeros_like(self._hold)
        positions = np.array([np.interp(t, times, column) for column in self._positions.T])
        velocities = np.array([np.interp(t, times, column) for column in self._velocities.T])
        return positions, velocities
