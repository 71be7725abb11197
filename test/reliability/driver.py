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
from test.nodes.conftest import until, wait_for

ANSWER_WAIT = 5.0  # seconds a parameter service's answer is waited for before the request goes again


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


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def poses_heard(values: dict[str, str]) -> int:
    """Poses the recogniser's diagnostics count as heard: queued for its worker, or refused on arrival."""
    return sum(int(values[k]) for k in ("poses_received", "poses_wrong_frame", "poses_without_model"))


def recogniser_idle(
    driver: Driver, since_ns: int = 0, heard: int | None = None, timeout: float = 30.0
) -> tuple[int, dict[str, str]]:
    """Wait until the recogniser has finished with every pose it heard (``heard`` of them, if given):
    two of its diagnostics after ``since_ns``, half a second or more apart, with nothing queued and the
    same poses heard and batches done (``Driver.wait_for_settled``: a batch under way as the first was
    published shows in the second). Returns the second's receive time and values."""

    def ready(values: dict[str, str]) -> bool:
        return values["inbox_length"] == "0" and (heard is None or poses_heard(values) == heard)

    keys = ("poses_received", "poses_wrong_frame", "poses_without_model", "batches")
    what = "the recogniser idle" + ("" if heard is None else f" with {heard} poses heard")
    return driver.wait_for_settled("hdb_recogniser", keys, since_ns, ready, timeout, what)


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
        self.poses_sent = 0  # every pose this driver has published on /human/pose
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
        with self.lock:
            self.poses_sent += 1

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

    def keep_joints(
        self,
        names: Sequence[str] | None,
        positions: Sequence[float] = (),
        rate: float = 50.0,
        *,
        velocities: Sequence[float] | None = None,
        lag_ns: int = 0,
    ) -> None:
        """Publish these joints at ``rate`` Hz from a thread until called again (``names`` None: stop),
        each message stamped ``lag_ns`` before it is sent (a state measured that long ago)."""
        if getattr(self, "_joints_thread", None) is not None:
            self._joints_stop.set()
            self._joints_thread.join()
            self._joints_thread = None
        if names is None:
            return
        self._joints_stop = threading.Event()

        def send() -> None:
            self.joints(names, positions, velocities, self.now_ns() - lag_ns)

        def run() -> None:
            while not self._joints_stop.wait(1.0 / rate):
                send()

        send()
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
        wait_for(condition, timeout, what)

    def wait_for_subscribers(self, publisher: object, count: int = 1, timeout: float = 30.0) -> None:
        self.wait_for(lambda: publisher.get_subscription_count() >= count, timeout, f"{count} subscriber(s)")

    def wait_for_pipeline(self, timeout: float = 30.0) -> None:
        """Every subscriber of a recogniser, synthesiser and sim robot pipeline (and this driver's) is in
        the graph, as the demo waits before its first pose. Without it the 1 kHz load test failed once in
        CI: the synthesiser received 8326 of the recogniser's 8336 paths (this driver all of them), the
        recogniser answering 57 ms after the synthesiser was ready, likely before its path publisher had
        matched the synthesiser's subscription (volatile: the paths before are lost)."""
        for topic, count in (("/hdb/robot_path", 2), ("/joint_trajectory", 2), ("/joint_states", 3)):
            self.wait_for(lambda t=topic, c=count: self.node.count_subscribers(t) >= c, timeout, f"{count} on {topic}")

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.received[topic])

    def since(self, topic: str, start_ns: int) -> list[Received]:
        with self.lock:
            return [r for r in self.received[topic] if r.received_ns >= start_ns]

    def _newest_first(
        self, name: str, since_ns: int, most: int | None = None
    ) -> list[tuple[int, int, DiagnosticStatus]]:
        """Up to ``most`` (all if None) diagnostic statuses named ``name`` received after ``since_ns``,
        newest first: its receive time, the header stamp of its array (when its node published it, on
        that node's clock) and itself."""
        found = []
        with self.lock:
            for received, array in reversed(self.diagnostics):
                if received < since_ns or len(found) == most:
                    break
                stamp = array.header.stamp.sec * NS + array.header.stamp.nanosec
                found += [(received, stamp, status) for status in reversed(array.status) if status.name == name]
        return found[:most]

    def statuses(self, name: str, since_ns: int = 0) -> list[tuple[int, int, DiagnosticStatus]]:
        """Every diagnostic status named ``name`` received after ``since_ns``, oldest first (``_newest_first``)."""
        return self._newest_first(name, since_ns)[::-1]

    def status(self, name: str, since_ns: int = 0) -> DiagnosticStatus | None:
        """The newest diagnostic status named ``name`` received after ``since_ns`` (the older not read)."""
        newest = self._newest_first(name, since_ns, most=1)
        return newest[0][2] if newest else None

    def status_values(self, name: str, since_ns: int = 0) -> dict[str, str]:
        status = self.status(name, since_ns)
        return {} if status is None else values_of(status)

    def wait_for_status(
        self,
        name: str,
        condition: Callable[[dict[str, str]], object],
        since_ns: int = 0,
        timeout: float = 30.0,
        what: str = "diagnostics",
    ) -> tuple[int, dict[str, str]]:
        """Wait until the newest status named ``name`` received after ``since_ns`` has values that meet
        ``condition``; returns when it was received and its values (``status_values(name, that time)``
        gives them, or newer ones, again)."""

        def newest(found: list[tuple[int, int, DiagnosticStatus]]) -> tuple[int, dict[str, str]] | None:
            values = values_of(found[-1][2])
            return (found[-1][0], values) if condition(values) else None

        return self._wait_on_statuses(name, since_ns, newest, timeout, what)

    def wait_for_settled(
        self,
        name: str,
        keys: Sequence[str],
        since_ns: int = 0,
        ready: Callable[[dict[str, str]], object] = lambda values: True,
        timeout: float = 30.0,
        what: str = "diagnostics to settle",
        apart_ns: int = NS // 2,
    ) -> tuple[int, dict[str, str]]:
        """Wait for two statuses named ``name`` received after ``since_ns``, the newest and one published
        ``apart_ns`` or more before it, that both meet ``ready`` and give the same ``keys`` (counters
        that only grow): nothing they count changed in between, so work under way as the earlier was
        published is done (and shows) in the later. Returns the later's receive time and values.

        A node publishes its diagnostics on a timer, and some also when their state changes: the
        earlier is the newest at least ``apart_ns`` older, not simply the one before."""

        def settled(found: list[tuple[int, int, DiagnosticStatus]]) -> tuple[int, dict[str, str]] | None:
            received, published, newest = found[-1]
            earlier = [status for _, stamp, status in found if stamp <= published - apart_ns]
            if not earlier:
                return None
            first, second = values_of(earlier[-1]), values_of(newest)
            same = all(first.get(key) == second.get(key) for key in keys)
            return (received, second) if same and ready(first) and ready(second) else None

        return self._wait_on_statuses(name, since_ns, settled, timeout, what)

    def _wait_on_statuses(
        self,
        name: str,
        since_ns: int,
        pick: Callable[[list[tuple[int, int, DiagnosticStatus]]], tuple[int, dict[str, str]] | None],
        timeout: float,
        what: str,
    ) -> tuple[int, dict[str, str]]:
        """Wait until ``pick`` finds what it looks for in the statuses named ``name`` since ``since_ns``."""
        met: list[tuple[int, dict[str, str]]] = []

        def found() -> bool:
            statuses = self.statuses(name, since_ns)
            if statuses and (picked := pick(statuses)) is not None:
                met.append(picked)
            return bool(met)

        try:
            self.wait_for(found, timeout, what)
        except AssertionError as error:
            newest = self.status_values(name, since_ns)
            raise AssertionError(f"{error}; the newest {name} diagnostics: {newest}") from None
        return met[0]

    def set_parameters(self, node: str, values: dict[str, object], timeout: float = 30.0) -> list[SetParametersResult]:
        """Set parameters of another node through its parameter service (as ``ros2 param set`` does).

        A request unanswered after ``ANSWER_WAIT`` is sent again: ``wait_for_service`` sees the
        service's request reader, but the service drops its answer when it has not matched our
        response reader within 100 ms (rmw_fastrtps #390, #467), which a loaded machine's discovery
        can take (once in a CI run: no answer in 30 s). Setting the same values again is harmless: a
        parameter set to the value it has is accepted as no change.
        """
        client = self.node.create_client(SetParameters, f"/{node}/set_parameters")
        deadline = time.monotonic() + timeout
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise AssertionError(f"/{node}/set_parameters not available within {timeout} s")
            request = SetParameters.Request()
            request.parameters = [
                ParameterMsg(name=name, value=Parameter(name, value=value).get_parameter_value())
                for name, value in values.items()
            ]
            while True:
                future = client.call_async(request)
                if until(future.done, min(ANSWER_WAIT, max(deadline - time.monotonic(), 0.0))):
                    return list(future.result().results)
                if time.monotonic() >= deadline:
                    raise AssertionError(f"no answer from /{node}/set_parameters within {timeout} s")
        finally:
            self.node.destroy_client(client)
