"""What every node shares: parameter declaration, QoS profiles, clock helpers and the main idiom."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

THROTTLE = 2.0  # seconds between repeats of a per-message warning

# State a late joiner needs (the model in use): like /tf_static.
MODEL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Paths and trajectories: one per window update, none dropped while a starved consumer (a busy
# machine) catches up; 500 is almost 2 s of updates at a 3.7 ms period, a few hundred kB.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500, reliability=ReliabilityPolicy.RELIABLE)
# A controller takes the newest command only (joint_trajectory_controller keeps one in a realtime
# buffer): a command that arrives while one waits replaces it instead of queueing behind it.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
# Robot state, as joint_state_broadcaster publishes it.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def sensor_qos(depth: int = 5) -> QoSProfile:
    """Best effort, so best-effort and reliable publishers both match; ``depth`` absorbs bursts."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=qos_profile_sensor_data.reliability,
        durability=qos_profile_sensor_data.durability,
    )


def declare(node: Node, name: str, default: object, description: str) -> object:
    """Declare one parameter with its default and description; returns its value."""
    return node.declare_parameter(name, default, ParameterDescriptor(description=description)).value


def now_ns(node: Node) -> int:
    return node.get_clock().now().nanoseconds


def spin(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """The Jazzy main idiom: init, make the node, spin until Ctrl-C or shutdown, clean up."""
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as error:  # a bad parameter: said once, clearly
        rclpy.logging.get_logger("hdb_collab").fatal(str(error))
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
