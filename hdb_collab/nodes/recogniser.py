"""hdb_recogniser: human poses in, the predicted robot path (and human path) out, per window update.

Loads ``model_path`` at start and reloads whenever ``hdb/model`` announces a model file (unless it
is the one the node is moving to: the newest announcement wins). A model is loaded in a worker
thread and swapped in between two updates, the window carried over (``LiveRecognition.swap``), so
no update is lost. A model that cannot be read, or is built for joints the robot does not have, is
refused and the model in use kept; without any usable model the node stays up and waits for an
announcement. One refused for the configuration (a window too long for it) is tried again at the next
change of the configuration, and a change whose model refuses it is set back.

Newest wins (``live.worker``): the pose subscription only queues poses; the recognition thread
observes every one and predicts for the newest window update, so a busy machine answers late
poses with fresh answers instead of queueing stale ones. Poses in another frame than the model's,
with NaN, going backwards, and answers whose recognition cost says the person is far from every
demonstration are not used (a hold is sent instead of a wild path); all is counted on
``/diagnostics``.

A model of several tasks (demonstrations from several folders, ``bags/<task>/...``): the task the
method recognises is announced on ``hdb/task`` whenever it changes (latched, so a late joiner
hears the current one), and it and its confidence are on ``/diagnostics``.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor, wait
from typing import NamedTuple

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from hdb_collab.core import HierarchicalDatabase, ModelFileError, RecognitionConfig, cancel
from hdb_collab.core.cancel import Cancelled, Stop, cancellable
from hdb_collab.core.demonstrations import first_repeated
from hdb_collab.core.methods import METHODS
from hdb_collab.core.model_file import model_sha256
from hdb_collab.core.recognition import SearchConfigError, check_search
from hdb_collab.core.stop_signals import stop_requested
from hdb_collab.core.stream import MAX_POSE_GAP, check_max_pose_gap
from hdb_collab.live.accounting import recogniser_line
from hdb_collab.live.conversions import (
    NS,
    ConversionError,
    encode_joint_trajectory,
    encode_path,
    path_points,
    pose_position,
    stamp_ns,
)
from hdb_collab.live.joint_states import JointStates
from hdb_collab.live.latency import StageTimes
from hdb_collab.live.recognition import (
    ConfidenceGate,
    LiveModel,
    LiveRecognition,
    check_method_options,
    check_window,
)
from hdb_collab.live.safety import state_beyond_magnitude
from hdb_collab.live.worker import Batch, PoseInbox, RecognitionWorker, Sample
from hdb_collab.nodes.common import (
    DIAGNOSTICS_QOS,
    ERROR,
    MODEL_QOS,
    OK,
    REALTIME_PARAMETERS,
    SIGNAL_CHECK,
    STREAM_QOS,
    THROTTLE,
    WARN,
    StartupStopped,
    check_node_arguments,
    check_timer_period,
    declare,
    declare_realtime_settings,
    diagnostic_status,
    guard_parameters,
    now_ns,
    publish_diagnostics,
    published,
    sensor_qos,
    spin,
    status_name,
    take_joint_state,
)

LOW_CONFIDENCE_ACTIONS = ("hold", "none")
STALE_JOINT_STATE = 0.5  # seconds: an older joint state is not used as the robot's state
RELOAD = {"method", "method_options", "window", "start_level", "cut_off", "transition_weight", "solver", "max_pose_gap"}
STARVED = 3  # window restarts in a row without an update: the poses are too far apart to be answered
FAILING = 3  # failed window updates in a row above which the method cannot answer at all (not one odd window)
PARAMETERS = (
    "model_path",
    "method",
    "method_options",
    "window",
    "start_level",
    "cut_off",
    "transition_weight",
    "solver",
    "max_pose_gap",
    "pose_queue_depth",
    "max_cost",
    "low_confidence_action",
    "hold_duration",
    "frame_id",
    "robot_joint_names",
    "diagnostics_period",
    "task_min_confidence",
)
STATIC = ("pose_queue_depth", "diagnostics_period")


def load_model(
    path: str,
    method: str,
    config: RecognitionConfig,
    options: Sequence[str] = (),
    sha: str | None = None,
    stop: Stop | None = None,
) -> tuple[LiveModel, str]:
    """Read a model file and make the live model of ``method`` set by ``options`` (runs in the loader
    thread); ``sha``: the file's hash, when the caller has just taken it. Once ``stop`` is true the
    read or the making of the method's live model ends with ``Cancelled``, and no model is made."""
    with cancellable(stop):
        sha = sha or model_sha256(path)
        db = HierarchicalDatabase.load(path)
        cancel.check(f"loading {path}")  # after the read, before a fit that may check nothing (hdb's)
        return LiveModel.of(db, method, config, label=path, options=options), sha


def check_parameters(values: dict[str, object]) -> RecognitionConfig:
    """The recognition configuration, once every parameter is usable (``ValueError`` says which is not)."""
    if values["method"] not in METHODS:
        raise ValueError(f"method {values['method']!r} is not registered; choose one of {sorted(METHODS)}")
    check_method_options(values["method"], values["method_options"])
    try:
        config = RecognitionConfig(
            window=values["window"],
            start_level=values["start_level"],
            cut_off=values["cut_off"],
            transition_weight=values["transition_weight"],
            solver=values["solver"],
        )
    except ValueError as error:
        raise ValueError(str(error)) from None
    check_max_pose_gap(values["max_pose_gap"])
    if values["pose_queue_depth"] < 1:
        raise ValueError(f"pose_queue_depth must be at least 1, got {values['pose_queue_depth']}")
    if not values["max_cost"] >= 0:
        raise ValueError(f"max_cost must be non-negative (0: no confidence check), got {values['max_cost']}")
    if (action := values["low_confidence_action"]) not in LOW_CONFIDENCE_ACTIONS:
        raise ValueError(f"low_confidence_action must be one of {list(LOW_CONFIDENCE_ACTIONS)}, got {action!r}")
    if not (np.isfinite(values["hold_duration"]) and values["hold_duration"] > 0):
        raise ValueError(f"hold_duration must be positive, got {values['hold_duration']}")
    if not 0 <= values["task_min_confidence"] <= 1:
        raise ValueError(f"task_min_confidence must be in [0, 1], got {values['task_min_confidence']}")
    check_timer_period("diagnostics_period", values["diagnostics_period"])
    joints = [j for j in values["robot_joint_names"] if j]
    if (repeated := first_repeated(joints)) is not None:
        raise ValueError(f"robot_joint_names repeat a joint: {repeated!r} in {joints}")
    return config


class RefusedLoad(NamedTuple):
    """A model refused for the configuration or the robot's joints, to be tried again (``refused_load``)."""

    path: str
    announced: bool  # announced on hdb/model, not the model in use nor model_path's
    for_joints: bool  # refused for the robot's joints: a change of them tries it again too


class RecogniserNode(Node):
    def __init__(self, start_worker: bool = True, **node_options: object) -> None:
        super().__init__("hdb_recogniser", **node_options)
        declare_realtime_settings(self)
        self.model_path = declare(self, "model_path", "", "model file (.hdb) to load; empty: wait for hdb/model")
        self.method = declare(self, "method", "hdb", "registered method: hdb, or any other fitted on the model's demos")
        self.method_options = declare(
            self, "method_options", [""], "the method's hyper-parameters as field=value, e.g. blend_tasks=1 (hdb: none)"
        )
        declare(
            self,
            "window",
            4,
            "sliding window length n_W, in database periods; at most the model's longest demonstration",
        )
        declare(self, "start_level", 3, "first tree level searched (1 = root; deeper than the model: its deepest)")
        declare(self, "cut_off", 2.0, "keep nodes in sequences costing at most best + cut_off")
        declare(self, "transition_weight", 1.0, "lambda: weight of -log P(transition)")
        declare(self, "solver", "dp", "dp (dynamic programming) or exhaustive")
        self.max_pose_gap = declare(
            self,
            "max_pose_gap",
            MAX_POSE_GAP,
            "seconds: poses further apart (or jumping back further) restart the window; at least the model's period",
        )
        depth = declare(self, "pose_queue_depth", 200, "poses queued by the middleware (best effort)")
        declare(
            self, "max_cost", 3.0, "recognition cost above which no path is sent, in units of the demos' own (0: off)"
        )
        declare(self, "low_confidence_action", "hold", "on low confidence: hold (send a stop path once) or none")
        declare(self, "hold_duration", 0.5, "seconds of the hold path sent on low confidence")
        declare(self, "frame_id", "", "frame the poses must be in (empty: the model's frame)")
        declare(self, "robot_joint_names", [""], "the robot's joints (empty: those on joint_states)")
        diagnostics_period = declare(self, "diagnostics_period", 1.0, "seconds between /diagnostics messages")
        declare(self, "task_min_confidence", 0.9, "announce a new task on hdb/task once this confident (0: at once)")
        self.live: LiveRecognition | None = None
        self.config = guard_parameters(self, PARAMETERS, self.check_parameters, self.apply_parameters, STATIC)
        self.gate = ConfidenceGate(self.get_parameter("max_cost").value)

        self.path_pub = self.create_publisher(JointTrajectory, "hdb/robot_path", STREAM_QOS)
        self.human_pub = self.create_publisher(Path, "hdb/human_path", STREAM_QOS)
        self.task_pub = self.create_publisher(String, "hdb/task", MODEL_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.create_subscription(PoseStamped, "human/pose", self.on_pose, sensor_qos(depth))
        self.create_subscription(JointState, "joint_states", self.on_joint_state, sensor_qos())
        self.create_subscription(String, "hdb/model", self.on_model, MODEL_QOS)
        self.create_timer(diagnostics_period, self.publish_diagnostics)

        self.model_in_use: str | None = None
        self.sha: str | None = None
        self.settings_in_use: tuple | None = None  # what the model in use was loaded with (``settings``)
        self.parameters_in_use: dict[str, object] | None = None  # and as parameters (``load_parameters``)
        self.joint_states = JointStates()  # each joint's newest value, from every publisher
        self.joints_heard = 0  # how many joints it has: more tries a model refused for the joints again
        self.loader = ThreadPoolExecutor(max_workers=1, thread_name_prefix="model_loader")
        # Held to change or read what the node is moving to (a load, a swap); re-entered: announced and
        # apply_parameters look and request under it.
        self._load_lock = threading.RLock()
        # Set as the node is destroyed: the loader stops hashing or reading between two blocks, and
        # starts and logs nothing more (a 4 GB file took 7.5 s to hash, and the process waited for it).
        self._stopping = threading.Event()
        self.loading: Future | None = None
        self.loading_path: str | None = None
        self.loading_sha: str | None = None  # the load under way's hash, when an announcement took it
        self.loading_settings: tuple | None = None
        self.loading_parameters: dict[str, object] | None = None
        # Who asked for the load under way: a parameter change (refused, it is set back, ``refuse_load``),
        # and whether it is of an announced model, not the model in use nor model_path's.
        self.loading_changed = self.loading_announced = False
        # The newest model refused for the configuration or the robot's joints: an announced one, or any
        # with no model in use to set a change back to. The next change of the configuration tries it
        # again, and of the robot's joints one refused for them (it was never loaded again, and with no
        # model in use the node stayed without one).
        self.refused_load: RefusedLoad | None = None
        self._setting_back = False  # set_back's change of the parameters: it loads nothing
        # Set-backs asked for and not yet made, oldest first: the refusal's reason and the parameters of
        # the load refused. The executor makes them (``set_back_now``), where parameters change.
        self._set_backs: list[tuple[str, dict[str, object]]] = []
        self._set_back_signal = self.create_guard_condition(self.set_back_now)
        self._superseded = threading.Event()  # the load under way's: a newer request stops it
        # The newest announcement the loader thread has not read yet: newest wins, so a burst of them
        # costs one hash (each queued its own, and a model announced after 2000 waited for all).
        self._announcement: str | None = None
        self._announcement_lock = threading.Lock()
        self.inbox = PoseInbox()
        self.counts = dict.fromkeys(
            (
                "published",
                "superseded",
                "withheld",
                "holds",
                "failed",
                "unsent",
                "no_model",
                "wrong_frame",
                "repeated",
                "joint_states_rejected",
                "no_robot_state",
            ),
            0,
        )
        self.rejected: dict[str, int] = {}
        self.stage_times = StageTimes()  # of the answers published
        self.last_stamp: int | None = None
        self.last_refusal = ""
        self.failures_in_a_row, self.last_failure = 0, ""  # window updates failed since the last prediction
        self.last_level = OK
        self.task: str | None = None  # the recognised task, and the method's confidence in it
        self.task_confidence: float | None = None
        self.latest_task: str | None = None  # the newest answer's task, announced or not
        self.task_changes = 0
        self.worker = RecognitionWorker(
            self.inbox,
            lambda: self.live,
            self.robot_state_for_prediction,
            self.on_batch,
            before_batch=self.take_loaded,
            on_failure=lambda failure: self.get_logger().error(
                f"recognition thread survived {failure} (a bug: the batch is lost)", throttle_duration_sec=THROTTLE
            ),
            frame=self.expected_frame,
        )
        if self.model_path:
            self.request(self.model_path)
            # Ready before the first pose; a failure is logged by take_loaded. A stop signal meanwhile
            # abandons the load within one block read: before, SIGINT or SIGTERM waited for it to end.
            while not wait([self.loading], timeout=SIGNAL_CHECK).done:
                if stop_requested():
                    self.stop_loader()
                    raise StartupStopped(f"stopped while loading {self.model_path}")
            if isinstance(error := self.loading.exception(), SearchConfigError):
                raise ValueError(f"model_path {self.model_path}: {error}")  # the parameters are wrong, not the model
            self.take_loaded()
        if self.live is None:
            self.get_logger().warning("no usable model: waiting for one to be announced on hdb/model")
        if start_worker:
            self.worker.start()
        self.get_logger().info(
            f"ready: model {self.model_in_use}, max_cost {self.gate.max_cost}, "
            f"low_confidence_action {self.get_parameter('low_confidence_action').value}"
        )

    # --- parameters ---------------------------------------------------------------------------

    def check_parameters(self, values: dict[str, object]) -> RecognitionConfig:
        """``check_parameters``, and a window and a search configuration (HDB's) the model the change runs on
        can run, when that is the model in use. Any other (a new model_path's, an announced one loading or
        refused before) checks them as it is loaded (``LiveModel.of``), off this callback: against the model
        in use, a window fitting only the new model_path's was refused, and one too long for it taken."""
        config = check_parameters(values)
        if self.live is None or values["model_path"] not in ("", self.get_parameter("model_path").value):
            return config  # nothing loaded yet (nor the lock made), or a new model_path: its model checks
        with self._load_lock:  # the model in use and the one the change goes to, as one
            model = self.live.model if self.reload_target() == (self.model_in_use, False) else None
        if model is not None:
            check_window(config.window, model.longest_demonstration, model.period)
            if values["method"] == "hdb":
                check_search(model.level_sizes, config)
        return config

    def apply_parameters(self, config: RecognitionConfig, changed: set[str]) -> None:
        """An accepted change: a new model_path is loaded, a new recognition configuration reloads the model
        the node is moving to with it (``reload_target``); one setting back a refused change loads nothing.
        A set-back asked for meanwhile (the worker refused a load since this change was checked) is made
        first, here on the executor: this change then loads with the parameters as they will stay."""
        with self._load_lock:  # an announcement handled between the look and the request would be undone
            if not self._setting_back and self.set_back_now():
                config = self.config  # the set-back's apply checked it, with this change's values
            self.config = config
            self.model_path = self.get_parameter("model_path").value
            self.method = self.get_parameter("method").value
            self.method_options = self.get_parameter("method_options").value
            self.max_pose_gap = self.get_parameter("max_pose_gap").value
            self.gate.max_cost = float(self.get_parameter("max_cost").value)
            if not self._setting_back:  # set back: the model in use runs them already
                self.reload(changed)
        self.get_logger().info(f"parameters {sorted(changed)} changed")

    def reload(self, changed: set[str]) -> None:
        """Load what a change of ``changed`` asks for (the caller holds ``_load_lock``)."""
        if "model_path" in changed and self.model_path:
            self.refused_load = None  # the model named is newer
            self.request(self.model_path, changed=True)
        elif changed & RELOAD and (target := self.reload_target()) is not None:
            self.refused_load = None  # refused again, it is kept again
            self.request(target[0], changed=True, announced=target[1])
        elif "robot_joint_names" in changed:
            self.retry_refused()

    def retry_refused(self) -> None:
        """Load the model refused for the robot's joints again (``refused_load``), if any: the robot's
        joints have changed (one refused for the configuration waits for a change of it). Not a change's
        load: refused again, nothing is set back."""
        with self._load_lock:
            if self.refused_load is not None and self.refused_load.for_joints:
                refused, self.refused_load = self.refused_load, None
                self.request(refused.path, announced=refused.announced)

    def reload_target(self) -> tuple[str, bool] | None:
        """The model a new configuration goes to, and whether it is an announced one (not the model in use
        nor model_path's): the newest model refused for the configuration (``refused_load``: the change may
        be what it needs), else the model the node is moving to, the one loading, else the one in use.
        Reloading the one in use dropped a model announced just before (latched: never sent again), and
        during the first load nothing reloaded it, so it ran with the configuration it was asked for. The
        caller holds ``_load_lock``."""
        if self.refused_load is not None:
            return self.refused_load.path, self.refused_load.announced
        if self.loading is not None:
            return self.loading_path, self.loading_announced
        return None if self.model_in_use is None else (self.model_in_use, False)

    def robot_joints(self) -> list[str] | None:
        """The robot's joint names: the parameter, else those of the newest joint state, else unknown."""
        named = [j for j in self.get_parameter("robot_joint_names").value if j]
        if named:
            return named
        if self.joint_states.names:
            return self.joint_states.names
        return None

    def expected_frame(self) -> str:
        return self.get_parameter("frame_id").value or (self.live.model.frame_id if self.live is not None else "")

    # --- models -------------------------------------------------------------------------------

    def settings(self) -> tuple:
        """What a model is loaded with besides its file: the same file loaded otherwise is another model."""
        return self.method, self.config, tuple(self.method_options), self.max_pose_gap

    def load_parameters(self) -> dict[str, object]:
        """``settings`` and model_path, as the parameters they come from: what a change whose load is
        refused is set back to, once they are the model in use's (``set_back``)."""
        method, config, options, max_pose_gap = self.settings()
        return {
            "model_path": self.model_path,
            "method": method,
            "method_options": list(options),
            "window": config.window,
            "start_level": config.start_level,
            "cut_off": config.cut_off,
            "transition_weight": config.transition_weight,
            "solver": config.solver,
            "max_pose_gap": max_pose_gap,
        }

    def request(self, path: str, sha: str | None = None, changed: bool = False, announced: bool = False) -> None:
        """Load ``path`` with the configuration as it is now; a load still under way is superseded.
        ``changed``: a parameter change asks for it; ``announced``: it is an announced model."""
        with self._load_lock:
            if self._stopping.is_set():
                return  # the node is being destroyed
            self.get_logger().info(f"loading model {path}")
            self.drop_load()
            superseded = self._superseded = threading.Event()
            self.loading_sha, self.loading_settings = sha, self.settings()
            self.loading_parameters = self.load_parameters()
            self.loading_changed, self.loading_announced = changed, announced
            self.loading = self.loader.submit(
                load_model,
                path,
                self.method,
                self.config,
                self.method_options,
                sha,
                lambda: self._stopping.is_set() or superseded.is_set(),
            )
            self.loading_path = path

    def drop_load(self) -> None:
        """Stop the load under way at its next check (``cancel``), or before it starts; it is never
        taken (the caller holds ``_load_lock``)."""
        self._superseded.set()
        if self.loading is not None:
            self.loading.cancel()
            self.loading = None

    def on_model(self, msg: String) -> None:
        """Leave the announcement to the loader thread: hashing a large file takes long, and this thread
        must stay free for the poses and for Ctrl-C. One waits at most, the newest."""
        with self._announcement_lock:
            waiting, self._announcement = self._announcement is not None, msg.data
        if not waiting:  # else the loader thread is yet to read the one waiting, and reads this instead
            self.loader.submit(self.announced)

    def announced(self) -> None:
        """Load the newest announcement unless it is the model the node is moving to (a late-joining or
        repeated announcement); one of the model in use drops a load under way (a rollback: compared
        with the model in use alone it was ignored, and the other model swapped in for good, latched)."""
        with self._announcement_lock:
            path, self._announcement = self._announcement, None
        with self._load_lock:
            self.refused_load = None  # newest wins: an older one is no longer tried again
        try:
            with cancellable(self._stopping.is_set):
                sha = model_sha256(path)
        except Cancelled:
            return  # the node is being destroyed
        except ModelFileError as error:
            if not self._stopping.is_set():
                self.refuse(f"hdb/model announced {path!r}: {error}")
            return
        with self._load_lock:  # take_loaded swaps under it: the model in use and the one loading agree
            wanted = (sha, self.settings())
            if self._stopping.is_set() or wanted == self.moving_to():
                return
            if self.loading is not None and wanted == (self.sha, self.settings_in_use):
                self.get_logger().info(
                    f"hdb/model announced {path}, the model in use: the load of {self.loading_path} dropped"
                )
                self.drop_load()
                return
            self.request(path, sha, announced=True)  # hashed once: a model file is read in full for it

    def moving_to(self) -> tuple[str | None, tuple | None]:
        """The hash (None: not known until it is loaded) and settings of the model the node will be using
        once the load under way, if any, is taken (the caller holds ``_load_lock``)."""
        if self.loading is not None:
            return self.loading_sha, self.loading_settings
        return self.sha, self.settings_in_use

    def refuse(self, reason: str) -> None:
        kept = f"keeping {self.model_in_use}" if self.model_in_use else "no model in use, waiting for an announcement"
        self.last_refusal = reason
        self.get_logger().error(f"model refused ({kept}): {reason}")

    def refuse_load(self, reason: str, refused_for: str = "") -> None:
        """Refuse the model just loaded (the caller holds ``_load_lock``). One refused for the configuration
        or the robot's joints (``refused_for``: "configuration" or "joints"), if announced or if no model
        is in use, is tried again at the next change of the configuration, or of the joints when refused
        for them (``refused_load``). A change's load leaves
        no parameter naming what does not run: the change of an announced model goes to the model in use
        instead, any other (model_path's model, the model in use, a file of its path rewritten since) is
        set back."""
        self.refuse(reason)
        if refused_for and (self.loading_announced or self.model_in_use is None):
            self.refused_load = RefusedLoad(self.loading_path, self.loading_announced, refused_for == "joints")
        if not self.loading_changed or self.model_in_use is None:
            return
        if self.loading_announced and self.loading_path != self.model_in_use:  # else a reload reads the file refused
            self.get_logger().info(f"the parameter change goes to {self.model_in_use}, the model in use, instead")
            self.request(self.model_in_use, changed=True)
        else:
            self.set_back(reason)

    def set_back(self, reason: str) -> None:
        """Ask the executor to set the parameters of the load just refused back to the model in use's
        (``set_back_now``; the caller holds ``_load_lock``). Parameters change on the executor alone: set
        here, on the worker thread that refused the load, they raced a change arriving through the
        parameter service, and each was checked without the other's values. What the node loads with
        goes back at once: a load asked for before the executor sets the parameters back (an announced
        model) takes the settings of the model in use, not the refused ones."""
        self.method, self.config, options, self.max_pose_gap = self.settings_in_use
        self.method_options, self.model_path = list(options), self.parameters_in_use["model_path"]
        self._set_backs.append((reason, dict(self.loading_parameters)))
        self._set_back_signal.trigger()

    def set_back_now(self) -> bool:
        """Set the parameters of each load refused back to the model in use's (``parameters_in_use``): a
        change whose model refused it is refused as a whole, the model in use and its window kept, and
        neither ``ros2 param get`` nor a later load (an announcement, a reload) takes the values refused.
        A parameter changed again since the refusal keeps its newer value: that change's load decides.
        Runs on the executor (the signal's callback, or a change's apply); True if anything was set."""
        set_any = False
        with self._load_lock:
            while self._set_backs:
                reason, refused = self._set_backs.pop(0)
                current = {name: self.get_parameter(name).value for name in self.parameters_in_use}
                back = {
                    name: value
                    for name, value in self.parameters_in_use.items()
                    if current[name] == refused[name] and value != current[name]
                }
                if not back:
                    continue
                said = ", ".join(f"{name} {value!r}" for name, value in back.items())
                self._setting_back = True
                try:
                    result = self.set_parameters_atomically([Parameter(n, value=v) for n, v in back.items()])
                finally:
                    self._setting_back = False
                if result.successful:
                    set_any = True
                    self.get_logger().warning(
                        f"parameter change set back to {said} (those of {self.model_in_use}, in use): {reason}"
                    )
                else:
                    self.get_logger().error(f"parameter change not set back to {said}: {result.reason}")
        return set_any

    def take_loaded(self) -> None:
        """Swap in a model the loader finished (the worker calls this between batches only), all under
        ``_load_lock``: an announcement compared meanwhile sees the model loading or the one in use."""
        with self._load_lock:
            if self.loading is None or not self.loading.done():
                return
            future, self.loading = self.loading, None
            try:
                model, sha = future.result()
            except Cancelled:
                return  # stopped half-way (a read or a fit): nothing of it is used
            except SearchConfigError as error:  # named: the message says "the model"
                self.refuse_load(f"{self.loading_path}: {error}", refused_for="configuration")
                return
            except (ModelFileError, OSError, ValueError) as error:
                self.refuse_load(str(error))
                return
            robot = self.robot_joints()
            if robot is not None and not set(model.joint_names) <= set(robot):
                missing = sorted(set(model.joint_names) - set(robot))
                self.refuse_load(
                    f"model {model.label} is built for joints {list(model.joint_names)}, the robot has {robot} "
                    f"(no {missing})",
                    refused_for="joints",
                )
                return
            if self.live is None:
                self.live = LiveRecognition(model, max_pose_gap=self.max_pose_gap)
                replayed = 0
            else:
                self.live.max_pose_gap = self.max_pose_gap
                replayed = self.live.swap(model)
            self.gate.reset()
            self.failures_in_a_row = 0  # the failures were the previous model's or configuration's
            self.sha, self.settings_in_use = sha, self.loading_settings
            self.parameters_in_use, self.model_in_use = self.loading_parameters, model.label
            if self.refused_load is None:  # else its refusal stays on /diagnostics: it is newer
                self.last_refusal = ""
            method, config = self.settings_in_use[:2]
        options = "".join(f", {o.strip()}" for o in self.method_options if o.strip())
        self.get_logger().info(
            f"using model {model.label} ({self.method}{options}, period {model.period * 1e3:.3f} ms, "
            f"joints {list(model.joint_names)}, frame {model.frame_id!r}; {replayed} recent states replayed "
            "into the window)"
        )
        if method == "hdb" and config.start_level > (depth := len(model.level_sizes)):
            self.get_logger().warning(
                f"start_level {config.start_level} is deeper than model {model.label}, of {depth} levels: "
                f"its search starts at level {depth}, the deepest"
            )

    # --- input --------------------------------------------------------------------------------

    def on_joint_state(self, msg: JointState) -> None:
        if take_joint_state(self, self.joint_states, msg) is not None:
            self.counts["joint_states_rejected"] += 1
            return
        names = self.joint_states.names
        if len(names) > self.joints_heard:  # a joint first heard (a gripper publishing apart)
            self.joints_heard = len(names)
            if not any(self.get_parameter("robot_joint_names").value):  # the robot's joints grew
                self.retry_refused()
        live = self.live
        if live is not None and not set(live.model.joint_names) <= set(names):
            self.get_logger().error(
                f"joint_states names {names}, the model in use is built for "
                f"{list(live.model.joint_names)}: its paths cannot be executed by this robot; announce a model "
                "built for its joints",
                throttle_duration_sec=THROTTLE,
            )

    def robot_state(self) -> np.ndarray | None:
        """The robot's latest state ``[p, v, ...]`` in the model's joints, if known and fresh.

        Velocities a driver does not measure (none, or NaN) count as 0; positions must be finite, and
        neither beyond any joint's (``MAX_MAGNITUDE``): on 1e200 rad hdb_track answered 1e193, and the
        synthesiser refuses such a start anyway.
        """
        live = self.live
        if live is None:
            return None
        try:
            state = self.joint_states.reading(live.model.joint_names)
        except ConversionError:
            return None  # joints never heard: on_joint_state says so
        if np.any((now_ns(self) - state.received_ns) / NS > STALE_JOINT_STATE):
            return None
        if not np.all(np.isfinite(state.positions)):
            problem = f"non-finite positions {state.positions.tolist()}"
        else:
            problem = state_beyond_magnitude(live.model.joint_names, state.positions, state.velocities)
        if problem is not None:
            self.get_logger().warning(
                f"joint_states not used as the robot's state: {problem}", throttle_duration_sec=THROTTLE
            )
            return None
        robot = np.zeros(2 * state.positions.shape[0])
        robot[0::2] = state.positions
        if state.velocities is not None:
            robot[1::2] = state.velocities
        return robot

    def robot_state_for_prediction(self) -> np.ndarray | None:
        """``robot_state()``, counting the predictions it leaves to the demonstrations' mean start state."""
        state = self.robot_state()
        if state is None:
            self.counts["no_robot_state"] += 1
        return state

    def on_pose(self, msg: PoseStamped) -> None:
        """Queue the pose for the recognition thread (never blocks, never predicts)."""
        log = self.get_logger()
        live = self.live
        if live is None:
            self.counts["no_model"] += 1
            log.warning("no model loaded: set model_path or announce one on hdb/model", throttle_duration_sec=THROTTLE)
            return
        frame = self.expected_frame()
        if frame and msg.header.frame_id != frame:
            self.counts["wrong_frame"] += 1
            log.warning(
                f"human/pose ignored: frame_id {msg.header.frame_id!r}, the model's is {frame!r}",
                throttle_duration_sec=THROTTLE,
            )
            return
        stamp = stamp_ns(msg.header.stamp)
        if stamp == self.last_stamp:
            self.counts["repeated"] += 1  # the stream takes it as no new instant
        self.last_stamp = stamp
        axes = live.model.human_axes  # a swap to other axes or frame before the worker takes it refuses it
        self.inbox.put(Sample(stamp, pose_position(msg, axes), msg.header.frame_id, time.monotonic_ns(), axes))

    # --- output -------------------------------------------------------------------------------

    def on_batch(self, batch: Batch) -> None:
        """Publish the batch's answer (or a hold, or nothing) and count what happened (worker thread)."""
        log = self.get_logger()
        for _, refusal in batch.rejected:  # counted as poses_rejected_<kind>
            self.rejected[refusal.kind] = self.rejected.get(refusal.kind, 0) + 1
            log.warning(f"human/pose ignored: {refusal}", throttle_duration_sec=THROTTLE)
        if batch.clock_jumps:
            log.warning(
                f"human/pose stamps jumped back {batch.clock_jumps[-1]:.3f} s (a tracker restart, a looped bag, "
                "a sim-time reset): the window restarted on the new clock",
                throttle_duration_sec=THROTTLE,
            )
        if batch.restarted:
            self.gate.reset()
            log.info("a gap in human/pose restarted the window", throttle_duration_sec=THROTTLE)
            if self.live.restarts_in_a_row >= STARVED:
                log.warning(self.starved_message(), throttle_duration_sec=THROTTLE)
        self.counts["superseded"] += batch.superseded
        if batch.newest is None:
            return
        if batch.error is not None:
            self.counts["failed"] += 1
            self.failures_in_a_row, self.last_failure = self.failures_in_a_row + 1, batch.error
            log.warning(f"no prediction for this window: {batch.error}", throttle_duration_sec=THROTTLE)
            return
        self.failures_in_a_row = 0
        live, prediction = self.live, batch.prediction
        verdict = self.gate.judge(live.model, prediction, live.recent_states)
        if not verdict.confident:
            self.counts["withheld"] += 1
            log.warning(
                f"low confidence: recognition cost {verdict.cost:.3g} per state > {self.gate.threshold:.3g} "
                f"(max_cost {self.gate.max_cost:.3g}, once lost {self.gate.regain:g} of it); "
                "the person is far from every demonstration, no path sent",
                throttle_duration_sec=THROTTLE,
            )
            if verdict.lost:
                self.hold(batch.newest)
                self.publish_diagnostics()
            return
        if self.last_level == WARN and self.level()[0] == OK:
            self.publish_diagnostics()
        path = prediction.robot_path
        times, points = path_points(path.times, path.points, path.duration)
        answer = encode_joint_trajectory(batch.newest.stamp_ns, "", live.model.joint_names, times, points)
        if not published(self, self.path_pub, answer):
            self.counts["unsent"] += 1  # Ctrl-C shut the context down while this answer was being made
            return
        self.counts["published"] += 1
        newest = batch.newest
        self.stage_times.add(
            queue_wait=(batch.started_ns - newest.arrived_ns) / 1e9,
            compute=batch.seconds,
            in_node=(time.monotonic_ns() - newest.arrived_ns) / 1e9,
        )
        if prediction.human_path is not None:
            human = encode_path(
                batch.newest.stamp_ns, batch.newest.frame_id, live.model.human_axes, prediction.human_path
            )
            published(self, self.human_pub, human)
        self.announce_task(prediction.task, prediction.task_confidence)

    def announce_task(self, task: str | None, confidence: float | None) -> None:
        """Publish the recognised task on ``hdb/task`` when it changes to one the method is sure of.

        At a person's rest pose, shared by every task, the most probable task flickers; an
        application reacting to ``hdb/task`` hears a change only at ``task_min_confidence``
        (methods that give no confidence: at every change; methods that name no task: never).
        """
        self.latest_task, self.task_confidence = task, confidence
        if task is None or task == self.task:
            return
        if confidence is not None and confidence < self.get_parameter("task_min_confidence").value:
            return
        self.task = task
        self.task_changes += 1
        published(self, self.task_pub, String(data=task))
        self.get_logger().info(
            f"task recognised: {task!r}" + (f" (confidence {confidence:.2f})" if confidence is not None else ""),
            throttle_duration_sec=THROTTLE,
        )

    def hold(self, sample: Sample) -> None:
        """On losing confidence: a path that stays where the robot is (once), if the robot's joints are known."""
        if self.get_parameter("low_confidence_action").value != "hold":
            return
        state = self.robot_state()
        if state is None:
            self.get_logger().warning(
                "low confidence and the robot's joints are unknown: no hold sent", throttle_duration_sec=THROTTLE
            )
            return
        here = state[0::2]
        duration = float(self.get_parameter("hold_duration").value)
        still = encode_joint_trajectory(
            sample.stamp_ns, "", self.live.model.joint_names, np.array([0.0, duration]), np.vstack([here, here])
        )
        if not published(self, self.path_pub, still):
            return
        self.counts["holds"] += 1
        self.get_logger().warning(f"low confidence: hold sent at {here.tolist()}", throttle_duration_sec=THROTTLE)

    # --- diagnostics --------------------------------------------------------------------------

    def level(self) -> tuple[bytes, str]:
        if self.live is None:
            return ERROR, "no usable model" + (f": {self.last_refusal}" if self.last_refusal else "")
        robot = self.robot_joints()
        if robot is not None and not set(self.live.model.joint_names) <= set(robot):
            return ERROR, f"the model's joints {list(self.live.model.joint_names)} are not the robot's {robot}"
        if self.live.restarts_in_a_row >= STARVED:
            return WARN, self.starved_message()
        if self.failures_in_a_row > FAILING:
            return WARN, f"no answers: the last {self.failures_in_a_row} predictions failed: {self.last_failure}"
        if self.worker.failed:
            return WARN, f"the recognition thread {self.worker.survived}"
        if self.gate.low:
            return (
                WARN,
                f"low confidence: recognition cost {self.gate.last_cost:.3g}, confident again at "
                f"{self.gate.threshold:.3g} or below (max_cost {self.gate.max_cost:.3g})",
            )
        if not self.worker.alive and self.worker.batches:
            return ERROR, "the recognition thread stopped"
        if self.last_refusal:  # an announced model or a reload with new parameters could not be used
            return WARN, f"using {self.model_in_use}, a newer model or configuration refused: {self.last_refusal}"
        return OK, f"using {self.model_in_use}"

    def starved_message(self) -> str:
        live, gap = self.live, self.live.last_gap
        apart = f"poses {gap:.3f} s apart" if gap > 0 else f"stamps jumping back {-gap:.3f} s"
        return (
            f"no answers: every pose restarts the window ({live.restarts_in_a_row} in a row: {apart}, more than "
            f"max_pose_gap {live.gap_bound:.3f} s); a tracker this slow needs a larger max_pose_gap"
        )

    def publish_diagnostics(self) -> None:
        level, message = self.level()
        self.last_level = level
        live = self.live
        values = {
            "model": self.model_in_use or "",
            "model_sha256": self.sha or "",
            "frame_id": self.expected_frame(),
            "window_updates": live.updates if live else 0,
            "paths_published": self.counts["published"],
            "superseded_newest_wins": self.counts["superseded"],
            "withheld_low_confidence": self.counts["withheld"],
            "holds_sent": self.counts["holds"],
            "prediction_failures": self.counts["failed"],
            "unsent_shutting_down": self.counts["unsent"],  # as the closing line's unsent
            "prediction_failures_in_a_row": self.failures_in_a_row,
            "window_restarts": live.restarts if live else 0,
            "clock_jumps_backwards": live.clock_jumps if live else 0,
            "window_restarts_in_a_row": live.restarts_in_a_row if live else 0,
            "max_pose_gap": live.gap_bound if live else self.max_pose_gap,
            "poses_received": self.inbox.received,
            "poses_without_model": self.counts["no_model"],
            "poses_wrong_frame": self.counts["wrong_frame"],
            "poses_repeated_stamp": self.counts["repeated"],
            "joint_states_rejected": self.counts["joint_states_rejected"],
            "predictions_without_robot_state": self.counts["no_robot_state"],
            "poses_rejected": sum(self.rejected.values()),
            **{f"poses_rejected_{kind.replace(' ', '_')}": count for kind, count in sorted(self.rejected.items())},
            "inbox_length": len(self.inbox),
            "inbox_largest": self.inbox.largest,
            "inbox_overflowed": self.inbox.overflowed,
            "last_cost_per_state": f"{self.gate.last_cost:.4g}",
            "max_cost": self.gate.max_cost,
            "last_refusal": self.last_refusal,
            "task": self.task or "",
            "task_latest": self.latest_task or "",
            "task_confidence": "" if self.task_confidence is None else f"{self.task_confidence:.3f}",
            "task_changes": self.task_changes,
            "worker_failures": self.worker.failed,
            "batches": self.worker.batches,
            "busy_seconds": f"{self.worker.busy:.3f}",
            **self.stage_times.summary(),
        }
        publish_diagnostics(self, self.diagnostics_pub, [diagnostic_status(status_name(self), level, message, values)])

    def stop_loader(self) -> None:
        """Abandon any model load and wait for the loader thread, which stops within one block read (at
        most 1 MiB) or, making a method's live model, within one step of its fit or one window of its
        calibration (``cancel.check``): nothing of it logs after this."""
        with self._load_lock:  # a request either went out before this, or sees the flag and logs nothing
            self._stopping.set()
        self.loader.shutdown(wait=True, cancel_futures=True)

    def destroy_node(self) -> None:
        self.worker.stop()
        self.stop_loader()
        updates = self.live.updates if self.live is not None else 0
        c = self.counts
        self.get_logger().info(
            recogniser_line(
                updates, c["published"], c["superseded"], c["withheld"], c["failed"], c["unsent"], self.inbox.overflowed
            )
        )
        if self.worker.failed:
            self.get_logger().error(f"the recognition thread {self.worker.survived}")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    check_node_arguments("hdb_recogniser", __doc__, PARAMETERS + REALTIME_PARAMETERS, args)
    return spin(RecogniserNode, args, "hdb_recogniser")


if __name__ == "__main__":
    sys.exit(main())
