"""hdb_synthesiser: each robot path becomes a DMP trajectory from the robot's current joints.

The joints are read from ``joint_states`` by name and moved on to the path's stamp with their
velocities (the state is up to one joint-state period old). The trajectory is sent on
``joint_trajectory`` only if joint_trajectory_controller would accept it (``live.controller``).
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from hdb_collab.core.trajectory import TimedPath
from hdb_collab.live.controller import JointLimits, check_joint_trajectory
from hdb_collab.live.conversions import (
    NS,
    ConversionError,
    encode_joint_trajectory,
    joint_state_arrays,
    joint_trajectory_arrays,
    stamp_ns,
)
from hdb_collab.live.planning import DEFAULT_OUTPUT_PERIOD, PlanningError, plan_trajectory
from hdb_collab.nodes.common import STREAM_QOS, THROTTLE, declare, now_ns, sensor_qos, spin

HOLD = 0.2  # seconds a late trajectory is held at its goal beyond now, so it does not end in the past


class SynthesiserNode(Node):
    def __init__(self, **node_options: object) -> None:
        super().__init__("hdb_synthesiser", **node_options)
        self.period = declare(self, "output_period", DEFAULT_OUTPUT_PERIOD, "seconds between trajectory points")
        self.min_period = declare(
            self, "min_publish_period", 0.0, "at most one trajectory per this many seconds (0: one per path)"
        )
        self.limits = JointLimits(
            joint_names=tuple(declare(self, "limit_joint_names", ["*"], "joints the limits apply to; * = any other")),
            position_min=tuple(declare(self, "position_min", [-np.inf], "lower position bound per limit joint")),
            position_max=tuple(declare(self, "position_max", [np.inf], "upper position bound per limit joint")),
            max_velocity=tuple(declare(self, "max_velocity", [np.inf], "speed limit per limit joint")),
        )
        self.use_velocities = declare(self, "use_joint_velocities", True, "start the DMP at the robot's velocity")
        self.max_extrapolation = declare(
            self, "max_extrapolation", 0.1, "longest time (s) the joint state is moved on to the path stamp"
        )
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"output_period must be positive, got {self.period}")

        self.publisher = self.create_publisher(JointTrajectory, "joint_trajectory", STREAM_QOS)
        self.create_subscription(JointTrajectory, "hdb/robot_path", self.on_path, STREAM_QOS)
        self.create_subscription(JointState, "joint_states", self.on_joint_state, sensor_qos(10))
        self.joint_state: JointState | None = None
        self.pending: JointTrajectory | None = None
        self.last_publish = -np.inf
        self.published = self.rejected = 0
        if self.min_period > 0:
            self.create_timer(self.min_period, self.flush)

    def on_joint_state(self, msg: JointState) -> None:
        self.joint_state = msg

    def on_path(self, msg: JointTrajectory) -> None:
        if self.min_period > 0 and (now_ns(self) / NS) - self.last_publish < self.min_period:
            self.pending = msg  # the newest path waits for the timer
            return
        self.synthesise(msg)

    def flush(self) -> None:
        if self.pending is not None and (now_ns(self) / NS) - self.last_publish >= self.min_period:
            msg, self.pending = self.pending, None
            self.synthesise(msg)

    def current_joints(self, names: list[str], stamp: int) -> tuple[np.ndarray, np.ndarray | None]:
        """The robot's joints at ``stamp``: the newest joint state moved on with its velocities."""
        positions, velocities = joint_state_arrays(self.joint_state, names)
        state_stamp = stamp_ns(self.joint_state.header.stamp)
        if velocities is not None and state_stamp != 0 and stamp != 0:
            ahead = np.clip((stamp - state_stamp) / NS, -self.max_extrapolation, self.max_extrapolation)
            positions = positions + velocities * ahead
        return positions, velocities if self.use_velocities else None

    def synthesise(self, msg: JointTrajectory) -> None:
        log = self.get_logger()
        if self.joint_state is None:
            log.warning("no joint_states received yet: cannot start from the robot", throttle_duration_sec=THROTTLE)
            return
        try:
            names, times, points, _ = joint_trajectory_arrays(msg)
            path = TimedPath(times - times[0], points, duration=float(times[-1] - times[0]))
            current, velocity = self.current_joints(names, stamp_ns(msg.header.stamp))
            trajectory = plan_trajectory(path, names, current, velocity, self.period, self.limits)
        except (ConversionError, PlanningError, ValueError) as error:
            log.warning(f"hdb/robot_path not synthesised: {error}", throttle_duration_sec=THROTTLE)
            return
        stamp = stamp_ns(msg.header.stamp)
        times, positions, velocities = trajectory.times, trajectory.positions, trajectory.velocities
        late = (now_ns(self) - stamp) / NS + HOLD - times[-1]
        if stamp != 0 and late > 0:  # a path answered late would end in the past: hold the goal a little longer
            times = np.append(times, times[-1] + late)
            positions, velocities = np.vstack([positions, positions[-1]]), np.vstack([velocities, velocities[-1]])
        problems = check_joint_trajectory(names, times, positions, velocities)
        if problems:
            self.rejected += 1
            log.error(f"trajectory not sent, a controller would reject it: {problems}", throttle_duration_sec=THROTTLE)
            return
        self.publisher.publish(  # serialised directly: no Python object per point
            encode_joint_trajectory(stamp, msg.header.frame_id, names, times, positions, velocities)
        )
        self.last_publish = now_ns(self) / NS
        self.published += 1

    def destroy_node(self) -> None:
        self.get_logger().info(f"{self.published} trajectories published, {self.rejected} rejected")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return spin(SynthesiserNode, args)


if __name__ == "__main__":
    sys.exit(main())
