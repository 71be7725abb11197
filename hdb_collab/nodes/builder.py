"""hdb_builder: demonstration bags in, a model file out, announced on ``hdb/model``.

Reads every bag and reports every bad one (missing, damaged, wrong topics or types, stamps out of
order, a gap in the poses or joint states, joints missing, another frame, cut short), then builds
the database from the good ones if at least two remain (``strict``: refuse if any bag is bad). The
model is written atomically, so a failed or killed build leaves the previous model file as it was.
The builder publishes the model's path (reliable, transient local, depth 1) and exits once its
subscribers have it (waiting up to ``announce_timeout`` for one to be discovered); with
``keep_alive`` it stays up, so late joiners get the announcement too.

SIGINT or SIGTERM during the build ends it at once: no model is written (a previous model file is
left as it was), one line says so, and the exit code is 130 or 143 (128 + the signal's number, as
a shell reports a command the signal killed): a batch job that wrote nothing must not report
success. Once the model is being written a stop waits for the write to end; the model is then
complete, a stop only ends its announcement, and the exit code is 0.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from hdb_collab.bags import (
    MAX_GAP_INTERVALS,
    MAX_UNCOVERED_SHARE,
    MIN_GAP_BOUND,
    MIN_RELATIVE_DURATION,
    BagError,
    read_demonstration_bags,
)
from hdb_collab.core import DatabaseConfig, DemonstrationError, HierarchicalDatabase, ModelFileError
from hdb_collab.core.atomic import unwritable
from hdb_collab.core.stop_signals import Interrupted, StopRequest, stop_on_signals
from hdb_collab.live.conversions import ConversionError, check_axes
from hdb_collab.nodes.common import (
    MODEL_QOS,
    SIGNAL_CHECK,
    check_node_arguments,
    declare,
    init,
    parameter_refusal,
    warn_unknown_parameters,
)

MIN_GOOD_BAGS = 2

PARAMETERS = (
    "demonstrations",
    "human_topic",
    "human_axes",
    "robot_topic",
    "joint_names",
    "sample_period",
    "output",
    "keep_alive",
    "announce_timeout",
    "strict",
    "min_relative_duration",
    "max_uncovered_share",
    "max_stream_gap",
    "min_node_size",
    "variability_threshold",
    "max_levels",
    "seed",
    "kmeans_restarts",
)


class BuildError(RuntimeError):
    """No model was built; the previous model file, if any, is unchanged."""


def check_parameters(values: dict[str, object]) -> DatabaseConfig:
    """The database configuration, once every parameter is usable; ``ValueError`` names the first that is not."""
    try:
        check_axes(values["human_axes"])
    except ConversionError as error:
        raise ValueError(f"human_axes: {error}") from None
    for name in ("sample_period", "announce_timeout", "max_stream_gap"):
        if not (np.isfinite(values[name]) and values[name] >= 0):
            raise ValueError(f"{name} must be finite and non-negative, got {values[name]}")
    for name in ("min_relative_duration", "max_uncovered_share"):
        if not 0.0 <= values[name] < 1.0:
            raise ValueError(f"{name} must be in [0, 1), got {values[name]}")
    if not values["output"]:
        raise ValueError("output must name the model file to write")
    try:
        return DatabaseConfig(
            min_node_size=values["min_node_size"],
            variability_threshold=values["variability_threshold"],
            max_levels=values["max_levels"],
            seed=values["seed"],
            kmeans_restarts=values["kmeans_restarts"],
        )
    except ValueError as error:
        raise ValueError(f"database parameters: {error}") from None


def check_output(output: Path) -> None:
    """Raise ``BuildError`` naming why ``output`` cannot be written (a folder, or ``unwritable``'s
    reasons for its folder), before the bags are read: found when the model was saved, after the
    build, a folder was refused as "[Errno 21] Is a directory ...: the previous model is left as it
    was", and an output under a regular file as in a folder that "does not exist"."""
    if output.is_dir():
        example = output / "model.hdb"
        raise BuildError(f"cannot write {output}: it is a folder, not a model file (name one in it, {example} say)")
    if (problem := unwritable(output.parent)) is not None:
        raise BuildError(f"cannot write {output}: {problem}")


class BuilderNode(Node):
    def __init__(self, **node_options: object) -> None:
        super().__init__("hdb_builder", **node_options)
        folders = declare(self, "demonstrations", [""], "bag folders, folders of them (a task each), or of those")
        self.demonstrations = [d for d in folders if d]
        self.human_topic = declare(self, "human_topic", "/human/pose", "geometry_msgs/PoseStamped of the human")
        self.human_axes = list(declare(self, "human_axes", ["x", "y"], "pose position axes used, among x, y, z"))
        self.robot_topic = declare(self, "robot_topic", "/joint_states", "sensor_msgs/JointState of the robot")
        self.joint_names = [j for j in declare(self, "joint_names", [""], "joints (empty: the bag's)") if j]
        self.sample_period = declare(self, "sample_period", 0.0, "seconds (0: median human interval)")
        self.output = declare(self, "output", "model.hdb", "model file to write")
        self.keep_alive = declare(self, "keep_alive", False, "stay up after announcing (for late joiners)")
        self.ack_timeout = declare(self, "announce_timeout", 5.0, "seconds to wait for subscribers to get it")
        self.strict = declare(self, "strict", False, "refuse to build if any bag is bad (else build from the good)")
        self.min_relative_duration = declare(
            self, "min_relative_duration", MIN_RELATIVE_DURATION, "refuse a bag shorter than this x the median"
        )
        self.max_uncovered_share = declare(
            self, "max_uncovered_share", MAX_UNCOVERED_SHARE, "refuse a bag whose robot misses more of the poses' span"
        )
        self.max_stream_gap = declare(
            self,
            "max_stream_gap",
            0.0,
            f"seconds; refuse a bag whose poses or joint states pause longer (0: {MAX_GAP_INTERVALS:g} x the "
            f"stream's median interval, {MIN_GAP_BOUND:g} s at least)",
        )
        tree = DatabaseConfig()  # the defaults chosen by LOOCV, as offline
        declare(self, "min_node_size", tree.min_node_size, "a node with fewer samples is a leaf")
        declare(self, "variability_threshold", tree.variability_threshold, "leaf below this x root variability")
        declare(self, "max_levels", tree.max_levels, "deepest level of the tree")
        declare(self, "seed", tree.seed, "k-means seed (builds are deterministic)")
        declare(self, "kmeans_restarts", tree.kmeans_restarts, "k-means initialisations per split")
        self.config = check_parameters({name: self.get_parameter(name).value for name in PARAMETERS})
        self.add_on_set_parameters_callback(self._refuse_changes)
        self.started = time.perf_counter()  # of the build
        # Made first, so subscribers are discovered while the database builds.
        self.publisher = self.create_publisher(String, "hdb/model", MODEL_QOS)

    def _refuse_changes(self, parameters: list) -> SetParametersResult:
        """The build runs once, at start: a change could never take effect, so it is refused."""
        if not any(p.name in PARAMETERS for p in parameters):
            return SetParametersResult(successful=True)
        return SetParametersResult(
            successful=False, reason="hdb_builder builds once, at start: its parameters cannot change while it runs"
        )

    def kept(self) -> str:
        """What became of the model file when no model was written."""
        output = Path(self.output).absolute()
        return "the previous model is left as it was" if output.is_file() else "no model file is written"

    def build(self) -> HierarchicalDatabase:
        """Read the bags and build the database; raises ``BuildError`` (every bad bag logged first)."""
        log = self.get_logger()
        output = Path(self.output).absolute()
        if not self.demonstrations:
            raise BuildError("parameter demonstrations is empty: give bag folders or folders of them")
        check_output(output)
        self.started = time.perf_counter()
        try:
            found = read_demonstration_bags(
                self.demonstrations,
                self.human_topic,
                self.human_axes,
                self.robot_topic,
                self.joint_names,
                self.sample_period or None,
                self.min_relative_duration,
                self.max_uncovered_share,
                self.max_stream_gap or None,
            )
        except BagError as error:
            raise BuildError(str(error)) from error
        demos = found.demonstrations
        for bag, reason in found.bad.items():
            log.error(f"bad bag {bag}: {reason.removeprefix(f'bag {bag}: ')}")  # the reasons name it too
        for bag, (before, after) in found.trimmed.items():
            log.info(
                f"bag {bag}: {before} pose(s) before the robot's first joint state and {after} after its last left out"
            )
        kept = self.kept()
        if found.bad:
            summary = f"{len(found.bad)} bad bag(s), {len(demos)} good"
            if self.strict:
                raise BuildError(f"{summary}; strict is set, so no model is built: {kept}")
            if len(demos) < MIN_GOOD_BAGS:
                raise BuildError(f"{summary}, at least {MIN_GOOD_BAGS} are needed: {kept}")
            log.warning(f"{summary}: building from the {len(demos)} good bags only")
        elif len(demos) < 1:
            raise BuildError(f"no demonstration bags found in {self.demonstrations}: {kept}")
        elif len(demos) < MIN_GOOD_BAGS:
            # As with bad bags beside it: a model of one demonstration has no variation to learn,
            # and the recogniser's ip_mixture refuses it.
            found_in = f"only {len(demos)} demonstration bag in {self.demonstrations}"
            raise BuildError(f"{found_in}, at least {MIN_GOOD_BAGS} are needed: {kept}")
        log.info(
            f"{len(demos)} demonstrations, {sum(len(d) for d in demos)} samples at {demos[0].period * 1e3:.3f} ms, "
            f"human frame {found.frame_id!r}"
        )
        try:
            return HierarchicalDatabase(self.config).fit(demos, sources=found.sources, human_frame=found.frame_id)
        except DemonstrationError as error:
            raise BuildError(f"{error}: {kept}") from error

    def write(self, db: HierarchicalDatabase) -> Path:
        """Save the model (atomically); raises ``BuildError``, the previous model file left as it was."""
        kept = self.kept()
        try:
            path = db.save(Path(self.output).absolute())
        except (ModelFileError, OSError) as error:
            raise BuildError(f"{error}: {kept}") from error
        self.get_logger().info(
            f"built {db.depth} levels, {db.levels[-1].size} leaves in {time.perf_counter() - self.started:.1f} s "
            f"-> {path}"
        )
        return path

    def announce(self, path: Path, requested: StopRequest) -> None:
        """Publish the model path; without keep_alive, first wait (up to the timeout) for a subscriber.

        A stop request ends the waits (checked every 0.1 s at most).
        """
        deadline = time.monotonic() + self.ack_timeout
        if not self.keep_alive:
            while self.publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
                if requested.is_set():
                    return
                time.sleep(0.02)  # discovery runs in the middleware's threads
        self.publisher.publish(String(data=str(path)))
        if self.keep_alive:
            return
        if self.publisher.get_subscription_count() == 0:
            self.get_logger().warning(f"no hdb/model subscriber within {self.ack_timeout} s")
            return
        while not self.publisher.wait_for_all_acked(Duration(seconds=0.1)):
            if requested.is_set():
                return
            if time.monotonic() >= deadline:
                self.get_logger().warning(f"not every hdb/model subscriber confirmed within {self.ack_timeout} s")
                return


def run(node: BuilderNode, requested: StopRequest) -> int:
    """Build, write and announce; the exit code (see the module's docstring)."""
    log = node.get_logger()
    try:
        with requested.raising(Interrupted):  # a stop raises here, wherever the build is
            db = node.build()
        path = node.write(db)  # a stop meanwhile is acted on once the model is in place
    except BuildError as error:
        log.fatal(f"no model built: {error}")
        return 1
    except Interrupted as stop:
        previous = Path(node.output).absolute()
        kept = f"; the previous model {previous} is left as it was" if previous.is_file() else ""
        log.fatal(f"build interrupted by {stop.name}: no model written{kept}")
        return stop.exit_code
    if not requested.is_set():
        node.announce(path, requested)
    if requested.is_set():
        name = signal.Signals(requested.signum).name
        log.info(f"stopped by {name}: the model {path} is written, its announcement ended")
        return 0
    if node.keep_alive:
        try:
            while not requested.is_set():
                rclpy.spin_once(node, timeout_sec=SIGNAL_CHECK)
        except ExternalShutdownException:
            pass
    return 0


def main(args: list[str] | None = None) -> int:
    check_node_arguments("hdb_builder", __doc__, PARAMETERS, args)
    # rclpy's handlers raised KeyboardInterrupt wherever the builder was (SIGINT during the build
    # exited 0, no model written) and let SIGTERM finish the build, replace the model and exit 0.
    with stop_on_signals() as requested:
        if not init(args, "hdb_builder", SignalHandlerOptions.NO):
            return 1
        node = None
        try:
            node = BuilderNode()
            warn_unknown_parameters(node, args)
            return run(node, requested)
        except (ValueError, ParameterException) as error:
            rclpy.logging.get_logger("hdb_builder").fatal(f"invalid parameter: {parameter_refusal(error)}")
            return 1
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
