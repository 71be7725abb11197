"""hdb_sim_robot: a minimal joint-trajectory follower standing in for a controller.

Publishes ``joint_states`` at ``rate`` and follows the newest ``joint_trajectory`` (replacing
the previous one, as joint_trajectory_controller does) by interpolation; see ``follower``.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from hdb_collab.core.demonstrations import first_repeated
from hdb_collab.live.conversions import NS, ConversionError, decode_joint_trajectory
from hdb_collab.live.follower import FollowerError, TrajectoryFollower
from hdb_collab.nodes.common import (
    COMMAND_QOS,
    REALTIME_PARAMETERS,
    STATE_QOS,
    THROTTLE,
    check_node_arguments,
    check_timer_rate,
    declare,
    declare_realtime_settings,
    guard_parameters,
    now_ns,
    spin,
)

PARAMETERS = ("joint_names", "initial_positions", "rate")
STATIC = ("joint_names", "initial_positions")


def check_parameters(values: dict[str, object]) -> tuple[list[str], list[float], float]:
    """Joint names, one start position per joint and the rate, once usable (``ValueError`` says why not)."""
    names, initial, rate = list(values["joint_names"]), list(values["initial_positions"]), values["rate"]
    if not names or any(not name for name in names):
        raise ValueError(f"joint_names must be distinct non-empty names, got {names}")
    if (repeated := first_repeated(names)) is not None:
        raise ValueError(f"joint_names must be distinct non-empty names: {repeated!r} is named twice in {names}")
    if len(initial) == 1:
        initial = initial * len(names)
    if len(initial) != len(names) or not np.all(np.isfinite(initial)):
        raise ValueError(f"initial_positions must be one finite value, or one per joint of {names}, got {initial}")
    return names, initial, check_timer_rate("rate", rate)


class SimRobotNode(Node):
    def __init__(self, **node_options: object) -> None:
        super().__init__("hdb_sim_robot", **node_options)
        declare_realtime_settings(self)
        declare(self, "joint_names", ["joint_1", "joint_2"], "the robot's joints")
        declare(self, "initial_positions", [0.0], "start positions; one value: for every joint")
        declare(self, "rate", 100.0, "joint_states per second")
        names, initial, rate = guard_parameters(self, PARAMETERS, check_parameters, self.apply_parameters, STATIC)
        self.follower = TrajectoryFollower(names, initial)
        self.publisher = self.create_publisher(JointState, "joint_states", STATE_QOS)
        # Raw: a synthesised trajectory has a point per output period, read with numpy, not as objects.
        self.create_subscription(JointTrajectory, "joint_trajectory", self.on_trajectory, COMMAND_QOS, raw=True)
        self.timer = self.create_timer(1.0 / rate, self.tick)
        self.rejected = 0
        self.get_logger().info(f"ready: joints {names} at {initial}, {rate} Hz")

    def apply_parameters(self, checked: tuple, changed: set[str]) -> None:
        if "rate" in changed:
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(1.0 / checked[2], self.tick)
            self.get_logger().info(f"publishing joint_states at {checked[2]} Hz")

    def on_trajectory(self, data: bytes) -> None:
        now = now_ns(self) / NS
        try:
            t = decode_joint_trajectory(data)
            self.follower.accept(
                t.joint_names, t.times, t.positions, t.velocities, t.stamp_ns / NS, now, t.field_lengths
            )
        except (ConversionError, FollowerError) as error:
            self.rejected += 1
            self.get_logger().error(f"joint_trajectory rejected: {error}", throttle_duration_sec=THROTTLE)

    def tick(self) -> None:
        stamp = self.get_clock().now()
        positions, velocities = self.follower.state(stamp.nanoseconds / NS)
        msg = JointState()
        msg.header.stamp = stamp.to_msg()
        msg.name = list(self.follower.joint_names)
        msg.position = positions.tolist()
        msg.velocity = velocities.tolist()
        self.publisher.publish(msg)

    def destroy_node(self) -> None:
        self.get_logger().info(f"{self.follower.accepted} trajectories followed, {self.rejected} rejected")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    check_node_arguments("hdb_sim_robot", __doc__, PARAMETERS + REALTIME_PARAMETERS, args)
    return spin(SimRobotNode, args, "hdb_sim_robot")


if __name__ == "__main__":
    sys.exit(main())
