"""The test's own ROS node: sends poses, joint states, paths and announcements, and records what comes back.

It runs on its own context and domain with an executor thread, like ``bench/live.py``'s driver.
Everything received is kept with its receive time (this process's clock, which the nodes share).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hdb_collab.live.conversions import NS, joint_trajectory_arrays, split_ns
from hdb_collab.nodes.common import DIAGNOSTICS_QOS, MODEL_QOS, STREAM_QOS, sensor_qos


@dataclass(frozen=True)
class Received:
    stamp_ns: int  # the message's header stamp
    received_ns: int
    data: bytes

    def trajectory(self) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray | None]:
        return joint_trajectory_arrays(deserialize_message(self.data, JointTrajectory))


def header_stamp(data: bytes) -> int:
    """The header stamp of a serialised message that starts with a std_msgs/Header."""
    return int.from_bytes(data[4:8], "little", signed=True) * NS + int.from_bytes(data[8:12], "little")


class Driver:
    def __init__(self, domain: int, name: str = "hdb_test_driver") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pose_pub = self.node.create_publisher(PoseStamped, "/human/pose", reliable)
        self.joint_pub = self.node.create_publisher(JointState, "/joint_states", reliable)
        self.path_pub = self.node.create_publisher(JointTrajectory, "/hdb/robot_path", STREAM_QOS)
        self.model_pub = self.node.create_publisher(String, "/hdb/model", MODEL_QOS)
        self.lock = threading.Lock()
        self.received: dict[str, list[Received]] = {"/hdb/robot_path": [], "/joint_trajectory": [], "/joint_states": []}
        deep = QoSProfile(depth=1000, reliability=STREAM_QOS.reliability)
        for topic in self.received:
            qos = sensor_qos(500) if topic == "/joint_states" else deep
            msg_type = JointState if topic == "/joint_states" else JointTrajectory
            self.node.create_subscription(msg_type, topic, lambda data, t=topic: self._on(t, data), qos, raw=True)
        self.diagnostics: list[tuple[int, DiagnosticArray]] = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, DIAGNOSTICS_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _on(self, topic: str, data: bytes) -> None:
        item = Received(header_stamp(data), self.now_ns(), data)
        with self.lock:
            self.received[topic].append(item)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        with self.lock:
            self.diagnostics.append((self.now_ns(), msg))

    def close(self) -> None:
        self.keep_joints(None)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Driver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- sending ------------------------------------------------------------------------------

    def pose(self, stamp_ns: int, x: float, y: float, frame_id: str = "world") -> None:
        msg = PoseStamped()
        msg.header.frame_id = frame_id
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(stamp_ns)
        msg.pose.position.x, msg.pose.position.y = float(x), float(y)
        msg.pose.orientation.w = 1.0
        self.pose_pub.publish(msg)

    def stream(
        self,
        positions: np.ndarray,
        period: float,
        *,
        stamps: Callable[[int, int], int] | None = None,
        frame_id: str = "world",
        rate: float | None = None,
        steady: bool = False,
    ) -> list[int]:
        """Send ``positions`` ``(N, 2)`` one every ``period`` s of wall time (or at ``rate`` Hz); returns the stamps.

        ``stamps(k, now_ns)`` gives pose k's stamp (default: the send time). ``steady`` stamps pose k
        at the first send time plus k intervals, as a tracker's clock would: a sender stalled by a
        busy machine then does not look like a gap in the person's movement.
        """
        interval = 1.0 / rate if rate else period
        first, step = self.now_ns(), round(interval * 1e9)
        sent = []
        began = time.monotonic()
        for k, (x, y) in enumerate(np.asarray(positions, dtype=float)):
            delay = began + k * interval - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            now = self.now_ns()
            stamp = first + k * step if steady else now if stamps is None else stamps(k, now)
            self.pose(stamp, x, y, frame_id)
            sent.append(stamp)
        return sent

    def joints(
        self,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float] | None = None,
        stamp_ns: int | None = None,
    ) -> None:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(self.now_ns() if stamp_ns is None else stamp_ns)
        msg.name = list(names)
        msg.position = [float(p) for p in positions]
        msg.velocity = [] if velocities is None else [float(v) for v in velocities]
        self.joint_pub.publish(msg)

    def keep_joints(self, names: Sequence[str] | None, positions: Sequence[float] = (), rate: float = 50.0) -> None:
        """Publish these joints at ``rate`` Hz from a thread until called again (``names`` None: stop)."""
        if getattr(self, "_joints_thread", None) is not None:
            self._joints_stop.set()
            self._joints_thread.join()
            self._joints_thread = None
        if names is None:
            return
        self._joints_stop = threading.Event()

        def run() -> None:
            while not self._joints_stop.wait(1.0 / rate):
                self.joints(names, positions)

        self.joints(names, positions)
        self._joints_thread = threading.Thread(target=run, daemon=True)
        self._joints_thread.start()

    def path(
        self, names: Sequence[str], times: Sequence[float], points: np.ndarray, stamp_ns: int | None = None
    ) -> int:
        msg = JointTrajectory()
        stamp = self.now_ns() if stamp_ns is None else stamp_ns
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(stamp)
        msg.joint_names = list(names)
        for t, point in zip(times, np.asarray(points, dtype=float), strict=True):
            p = JointTrajectoryPoint(positions=point.tolist())
            p.time_from_start.sec, p.time_from_start.nanosec = split_ns(int(round(t * NS)))
            msg.points.append(p)
        self.path_pub.publish(msg)
        return stamp

    def announce(self, path: str) -> None:
        self.model_pub.publish(String(data=str(path)))

    # --- waiting and reading ------------------------------------------------------------------

    def wait_for(self, condition: Callable[[], object], timeout: float = 30.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"{what} not reached within {timeout} s")
            time.sleep(0.02)

    def wait_for_subscribers(self, publisher: object, count: int = 1, timeout: float = 30.0) -> None:
        self.wait_for(lambda: publisher.get_subscription_count() >= count, timeout, f"{count} subscriber(s)")

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.received[topic])

    def since(self, topic: str, start_ns: int) -> list[Received]:
        with self.lock:
            return [r for r in self.received[topic] if r.received_ns >= start_ns]

    def status(self, name: str, since_ns: int = 0) -> DiagnosticStatus | None:
        """The newest diagnostic status named ``name`` received after ``since_ns``."""
        with self.lock:
            for received, array in reversed(self.diagnostics):
                if received < since_ns:
                    break
                for status in array.status:
                    if status.name == name:
                        return status
        return None

    def status_values(self, name: str, since_ns: int = 0) -> dict[str, str]:
        status = self.status(name, since_ns)
        return {} if status is None else {kv.key: kv.value for kv in status.values}

    def set_parameters(self, node: str, values: dict[str, object], timeout: float = 30.0) -> list[SetParametersResult]:
        """Set parameters of another node through its parameter service (as ``ros2 param set`` does)."""
        client = self.node.create_client(SetParameters, f"/{node}/set_parameters")
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise AssertionError(f"/{node}/set_parameters not available within {timeout} s")
            request = SetParameters.Request()
            request.parameters = [
                ParameterMsg(name=name, value=Parameter(name, value=value).get_parameter_value())
                for name, value in values.items()
            ]
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done():
                if time.monotonic() > deadline:
                    raise AssertionError(f"/{node}/set_parameters did not answer within {timeout} s")
                time.sleep(0.01)
            return list(future.result().results)
        finally:
            self.node.destroy_client(client)
