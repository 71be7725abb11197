"""hdb_builder: demonstration bags in, a model file out, announced on ``hdb/model``.

Builds the database from the bags, writes the model atomically, publishes its path (reliable,
transient local, depth 1) and exits once its subscribers have it (waiting up to
``announce_timeout`` for one to be discovered); with ``keep_alive`` it stays up, so late joiners
get the announcement too.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import String

from hdb_collab.bags import BagError, demonstrations_from_bags
from hdb_collab.core import DatabaseConfig, DemonstrationError, HierarchicalDatabase, ModelFileError
from hdb_collab.nodes.common import MODEL_QOS, declare


class BuilderNode(Node):
    def __init__(self, **node_options: object) -> None:
        super().__init__("hdb_builder", **node_options)
        self.demonstrations = [
            d for d in declare(self, "demonstrations", [""], "bag folders, or one folder of bag folders") if d
        ]
        self.human_topic = declare(self, "human_topic", "/human/pose", "geometry_msgs/PoseStamped of the human")
        self.human_axes = list(declare(self, "human_axes", ["x", "y"], "pose position axes used, among x, y, z"))
        self.robot_topic = declare(self, "robot_topic", "/joint_states", "sensor_msgs/JointState of the robot")
        self.joint_names = [j for j in declare(self, "joint_names", [""], "joints (empty: the bag's)") if j]
        self.sample_period = declare(self, "sample_period", 0.0, "seconds (0: median human interval)")
        self.output = declare(self, "output", "model.hdb", "model file to write")
        self.keep_alive = declare(self, "keep_alive", False, "stay up after announcing (for late joiners)")
        self.ack_timeout = declare(self, "announce_timeout", 5.0, "seconds to wait for subscribers to get it")
        self.config = DatabaseConfig(
            min_node_size=declare(self, "min_node_size", 20, "a node with fewer samples is a leaf"),
            variability_threshold=declare(self, "variability_threshold", 0.05, "leaf below this x root variability"),
            max_levels=declare(self, "max_levels", 8, "deepest level of the tree"),
            seed=declare(self, "seed", 0, "k-means seed (builds are deterministic)"),
            kmeans_restarts=declare(self, "kmeans_restarts", 3, "k-means initialisations per split"),
        )
        # Made first, so subscribers are discovered while the database builds.
        self.publisher = self.create_publisher(String, "hdb/model", MODEL_QOS)

    def build(self) -> Path:
        """Read the bags, build and save the model; raises BagError, DemonstrationError, ModelFileError."""
        if not self.demonstrations:
            raise BagError("parameter demonstrations is empty: give bag folders or a folder of bag folders")
        started = time.perf_counter()
        demos, sources = demonstrations_from_bags(
            self.demonstrations,
            self.human_topic,
            self.human_axes,
            self.robot_topic,
            self.joint_names,
            self.sample_period or None,
        )
        self.get_logger().info(
            f"{len(demos)} demonstrations, {sum(len(d) for d in demos)} samples at {demos[0].period * 1e3:.3f} ms"
        )
        db = HierarchicalDatabase(self.config).fit(demos, sources=sources)
        path = db.save(Path(self.output).absolute())
        self.get_logger().info(
            f"built {db.depth} levels, {db.levels[-1].size} leaves in {time.perf_counter() - started:.1f} s -> {path}"
        )
        return path

    def announce(self, path: Path) -> None:
        """Publish the model path; without keep_alive, first wait (up to the timeout) for a subscriber."""
        if not self.keep_alive:
            deadline = time.monotonic() + self.ack_timeout
            while self.publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)  # discovery runs in the middleware's threads
        self.publisher.publish(String(data=str(path)))
        if not self.keep_alive:
            if self.publisher.get_subscription_count() == 0:
                self.get_logger().warning(f"no hdb/model subscriber within {self.ack_timeout} s")
            elif not self.publisher.wait_for_all_acked(Duration(seconds=self.ack_timeout)):
                self.get_logger().warning(f"not every hdb/model subscriber confirmed within {self.ack_timeout} s")


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = BuilderNode()
        try:
            path = node.build()
        except (BagError, DemonstrationError, ModelFileError, OSError) as error:
            node.get_logger().fatal(f"no model built: {error}")
            return 1
        node.announce(path)
        if node.keep_alive:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as error:
        rclpy.logging.get_logger("hdb_builder").fatal(str(error))
        code = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
