"""Synthesis: any timed robot path becomes a DMP trajectory that starts at the robot's joints."""

from __future__ import annotations

import numpy as np

from hdb_collab.core.demonstrations import checked_state
from hdb_collab.core.dmp import DMP, DMPConfig
from hdb_collab.core.trajectory import TimedPath, Trajectory


def synthesise(
    path: TimedPath,
    current_joints: np.ndarray,
    period: float,
    config: DMPConfig | None = None,
    current_velocity: np.ndarray | None = None,
) -> Trajectory:
    """Encode ``path`` (resampled every ``period``) as DMPs and roll them out from ``current_joints``.

    The result ends at the path's last point with zero velocity: the rollout's last sample, already
    close to the goal (the path is held there for its final stretch), is placed on it at rest.
    """
    joints = path.points.shape[1]  # the path's
    current = checked_state(current_joints, joints, "current joint vector")
    if current_velocity is not None:
        current_velocity = checked_state(current_velocity, joints, "current joint velocity vector")
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period must be positive, got {period}")
    n_samples = max(3, int(np.ceil(path.duration / period - 1e-9)) + 1)
    dmp = DMP.fit(path.sample(np.arange(n_samples) * period), period, config)
    trajectory = dmp.rollout(current, period, start_velocity=current_velocity)
    return settle(trajectory, dmp.goal)


def settle(trajectory: Trajectory, goal: np.ndarray) -> Trajectory:
    """Place the last point on ``goal`` at rest, as a trajectory controller expects."""
    positions = trajectory.positions.copy()
    velocities = trajectory.velocities.copy()
    accelerations = trajectory.accelerations.copy()
    positions[-1], velocities[-1], accelerations[-1] = goal, 0.0, 0.0
    return Trajectory(trajectory.times, positions, velocities, accelerations)
