"""The live pipeline run offline, with no latency: the reference for what the ROS graph should do.

Human samples stream through ``LiveRecognition``; every window update is planned from the robot's
state at that instant (``plan_trajectory``) and handed to a ``TrajectoryFollower`` at once. The
robot starts at ``robot_start`` and moves only as the answers make it (DESIGN.md 6, closed loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdb_collab.live.controller import JointLimits
from hdb_collab.live.follower import TrajectoryFollower
from hdb_collab.live.planning import plan_trajectory
from hdb_collab.live.recognition import NS, LiveModel, LiveRecognition


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """The executed robot positions ``(K, J)`` at ``times`` (seconds from the first sample)."""

    times: np.ndarray
    positions: np.ndarray
    updates: int


def run_closed_loop(
    model: LiveModel,
    stamps_ns: np.ndarray,
    human_positions: np.ndarray,
    robot_start: np.ndarray,
    output_period: float,
    *,
    limits: JointLimits | None = None,
    sample_rate: float = 100.0,
    tail: float = 2.0,
) -> ClosedLoopRun:
    """Stream ``human_positions`` ``(N, len(axes))`` at ``stamps_ns`` ``(N,)``; sample the robot at ``sample_rate``.

    The robot is sampled from the first sample until ``tail`` seconds after the last one.
    """
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    live = LiveRecognition(model)
    follower = TrajectoryFollower(model.joint_names, robot_start)
    t0 = int(stamps_ns[0])
    seconds = (stamps_ns - t0) / NS
    samples = np.arange(0.0, seconds[-1] + tail, 1.0 / sample_rate)
    executed = np.empty((samples.shape[0], len(model.joint_names)))
    next_sample = 0
    for stamp, now, position in zip(stamps_ns.tolist(), seconds, human_positions, strict=True):
        while next_sample < samples.shape[0] and samples[next_sample] <= now:
            executed[next_sample] = follower.state(samples[next_sample])[0]
            next_sample += 1
        joints, velocity = follower.state(now)
        robot_state = np.empty(2 * joints.shape[0])
        robot_state[0::2], robot_state[1::2] = joints, velocity
        update = live.push(stamp, position, robot_state)
        if update is None:
            continue
        trajectory = plan_trajectory(
            update.prediction.robot_path, model.joint_names, joints, velocity, output_period, limits
        )
        follower.accept(
            model.joint_names, trajectory.times, trajectory.positions, trajectory.velocities, stamp=now, now=now
        )
    for k in range(next_sample, samples.shape[0]):
        executed[k] = follower.state(samples[k])[0]
    return ClosedLoopRun(times=samples, positions=executed, updates=live.updates)
