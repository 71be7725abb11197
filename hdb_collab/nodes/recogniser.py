"""hdb_recogniser: human poses in, the predicted robot path (and human path) out, per window update.

Loads ``model_path`` at start and reloads whenever ``hdb/model`` announces a model file (unless it
is the one in use). A model is loaded in a worker thread and swapped in between two updates, the
window carried over (``LiveRecognition.swap``), so no update is lost.
"""

from __future__ import annotations

import sys
from concurrent.futures import Future, ThreadPoolExecutor, wait

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from hdb_collab.core import HierarchicalDatabase, ModelFileError, RecognitionConfig, RecognitionError
from hdb_collab.core.model_file import file_sha256
from hdb_collab.core.stream import StreamError
from hdb_collab.live.conversions import (
    ConversionError,
    encode_joint_trajectory,
    encode_path,
    joint_state_arrays,
    path_points,
    pose_position,
    stamp_ns,
)
from hdb_collab.live.recognition import LiveModel, LiveRecognition, LiveUpdate
from hdb_collab.nodes.common import MODEL_QOS, STREAM_QOS, THROTTLE, declare, sensor_qos, spin


def load_model(path: str, method: str, config: RecognitionConfig) -> tuple[LiveModel, str]:
    """Read a model file and make the live model of ``method`` (runs in the loader thread)."""
    sha = file_sha256(path)
    db = HierarchicalDatabase.load(path)
    return LiveModel.of(db, method, config, label=path), sha


class RecogniserNode(Node):
    def __init__(self, **node_options: object) -> None:
        super().__init__("hdb_recogniser", **node_options)
        self.model_path = declare(self, "model_path", "", "model file (.hdb) to load; empty: wait for hdb/model")
        self.method = declare(self, "method", "hdb", "registered method: hdb, or any other fitted on the model's demos")
        self.config = RecognitionConfig(
            window=declare(self, "window", 4, "sliding window length n_W, in database periods"),
            start_level=declare(self, "start_level", 3, "first tree level searched (1 = root)"),
            cut_off=declare(self, "cut_off", 2.0, "keep nodes in sequences costing at most best + cut_off"),
            transition_weight=declare(self, "transition_weight", 1.0, "lambda: weight of -log P(transition)"),
            solver=declare(self, "solver", "dp", "dp (dynamic programming) or exhaustive"),
        )
        self.max_gap = declare(self, "max_gap", 5.0, "a gap longer than this many periods restarts the window")
        depth = declare(self, "pose_queue_depth", 200, "poses queued while an update runs (best effort)")

        self.path_pub = self.create_publisher(JointTrajectory, "hdb/robot_path", STREAM_QOS)
        self.human_pub = self.create_publisher(Path, "hdb/human_path", STREAM_QOS)
        self.create_subscription(PoseStamped, "human/pose", self.on_pose, sensor_qos(depth))
        self.create_subscription(JointState, "joint_states", self.on_joint_state, sensor_qos())
        self.create_subscription(String, "hdb/model", self.on_model, MODEL_QOS)
        self.create_timer(0.2, self.take_loaded)

        self.live: LiveRecognition | None = None
        self.sha: str | None = None
        self.joint_state: JointState | None = None
        self.loader = ThreadPoolExecutor(max_workers=1, thread_name_prefix="model_loader")
        self.loading: Future | None = None
        self.published = 0
        if self.model_path:
            self.request(self.model_path)
            wait([self.loading])  # ready before the first pose; a failure is logged by take_loaded
            self.take_loaded()

    def request(self, path: str) -> None:
        self.get_logger().info(f"loading model {path}")
        self.loading = self.loader.submit(load_model, path, self.method, self.config)

    def on_model(self, msg: String) -> None:
        path = msg.data
        try:
            if self.sha is not None and file_sha256(path) == self.sha:
                return  # the model in use (a late-joining announcement of it)
        except OSError as error:
            self.get_logger().error(f"hdb/model announced {path!r}, which cannot be read: {error}")
            return
        self.request(path)

    def take_loaded(self) -> None:
        """Swap in a model the loader finished (called between updates only)."""
        if self.loading is None or not self.loading.done():
            return
        future, self.loading = self.loading, None
        try:
            model, sha = future.result()
        except (ModelFileError, OSError, ValueError) as error:
            self.get_logger().error(f"model not loaded, keeping the one in use: {error}")
            return
        if self.live is None:
            self.live = LiveRecognition(model, max_gap=self.max_gap)
            replayed = 0
        else:
            replayed = self.live.swap(model)
        self.sha = sha
        self.get_logger().info(
            f"using model {model.label} ({self.method}, period {model.period * 1e3:.3f} ms, "
            f"joints {list(model.joint_names)}; {replayed} recent states replayed into the window)"
        )

    def on_joint_state(self, msg: JointState) -> None:
        self.joint_state = msg

    def robot_state(self) -> np.ndarray | None:
        """The robot's latest state ``[p, v, ...]`` in the model's joints, if known."""
        if self.joint_state is None or self.live is None:
            return None
        try:
            positions, velocities = joint_state_arrays(self.joint_state, self.live.model.joint_names)
        except ConversionError:
            return None
        state = np.zeros(2 * positions.shape[0])
        state[0::2] = positions
        if velocities is not None:
            state[1::2] = velocities
        return state if np.all(np.isfinite(state)) else None

    def on_pose(self, msg: PoseStamped) -> None:
        self.take_loaded()
        if self.live is None:
            self.get_logger().warning(
                "no model loaded yet: set model_path or announce one on hdb/model", throttle_duration_sec=THROTTLE
            )
            return
        try:
            update = self.live.push(
                stamp_ns(msg.header.stamp), pose_position(msg, self.live.model.human_axes), self.robot_state()
            )
        except StreamError as error:
            self.get_logger().warning(f"human/pose ignored: {error}", throttle_duration_sec=THROTTLE)
            return
        except (RecognitionError, ValueError) as error:
            self.get_logger().warning(f"no prediction for this window: {error}", throttle_duration_sec=THROTTLE)
            return
        if update is not None:
            self.publish(msg, update)

    def publish(self, pose: PoseStamped, update: LiveUpdate) -> None:
        """Both paths, serialised directly (no Python object per point), stamped with the pose's stamp."""
        model, prediction = self.live.model, update.prediction
        path = prediction.robot_path
        times, points = path_points(path.times, path.points, path.duration)
        self.path_pub.publish(encode_joint_trajectory(update.stamp_ns, "", model.joint_names, times, points))
        if prediction.human_path is not None:
            frame = pose.header.frame_id
            self.human_pub.publish(encode_path(update.stamp_ns, frame, model.human_axes, prediction.human_path))
        self.published += 1

    def destroy_node(self) -> None:
        self.loader.shutdown(wait=False, cancel_futures=True)
        updates = self.live.updates if self.live is not None else 0
        self.get_logger().info(f"{updates} window updates, {self.published} paths published")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return spin(RecogniserNode, args)


if __name__ == "__main__":
    sys.exit(main())
