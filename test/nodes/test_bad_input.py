"""Bad input at the node edges is logged and skipped; the nodes keep running (callbacks called directly).

The nodes' worker threads are not started: each test steps them by hand, one input at a time.
"""

import gc
import re
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.core.cancel import Cancelled
from hdb_collab.core.methods import HDBMethod
from hdb_collab.core.recognition import RecognitionConfig
from hdb_collab.core.tracking import HDBTrackMethod
from hdb_collab.datasets import load_pair
from hdb_collab.live.processes import use_discovery_profile
from hdb_collab.nodes.common import OK, WARN, spin
from hdb_collab.nodes.recogniser import RecogniserNode, load_model
from hdb_collab.nodes.sim_robot import SimRobotNode
from hdb_collab.nodes.synthesiser import SynthesiserNode
from test.conftest import ros_context, synthetic_demos
from test.nodes.conftest import wait_for


@pytest.fixture(scope="module")
def context():
    with ros_context() as context:
        yield context


def pose(t, x, y):
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + int(t), int((t % 1) * 1e9)
    msg.pose.position.x, msg.pose.position.y = x, y
    return msg


def test_the_recogniser_survives_a_missing_model_nan_poses_and_bad_announcements(context, tmp_path):
    node = RecogniserNode(
        start_worker=False,
        context=context,
        parameter_overrides=[Parameter("model_path", value=str(tmp_path / "missing.hdb"))],
    )

    def on_pose(msg):
        node.on_pose(msg)
        node.worker.step()

    try:
        assert node.live is None
        on_pose(pose(0.0, 1.0, 2.0))  # no model yet: logged
        node.on_model(String(data=str(tmp_path / "nothing.hdb")))  # unreadable: logged
        HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(synthetic_demos(3)).save(
            tmp_path / "m.hdb"
        )
        node.on_model(String(data=str(tmp_path / "m.hdb")))
        node.loader.submit(lambda: None).result(timeout=30)  # the loader thread has taken the announcement
        node.loading.result(timeout=30)
        node.take_loaded()
        assert node.live is not None
        node.set_parameters([Parameter("max_cost", value=0.0)])  # these poses are not near the demonstrations
        for k in range(10):
            on_pose(pose(0.01 * k, 0.1 * k, 0.0))
        published = node.counts["published"]
        on_pose(pose(0.1, float("nan"), 0.0))  # NaN: logged, skipped
        on_pose(pose(0.05, 0.0, 0.0))  # stamp going backwards: logged, skipped
        on_pose(pose(0.1, 1.0, 0.0))
        assert node.counts["published"] == published + 1
        assert node.rejected == {"NaN or infinite": 1, "backwards": 1}
        node.on_joint_state(JointState(name=["other"], position=[1.0]))  # joints missing: ignored
        on_pose(pose(0.11, 1.1, 0.0))
        assert node.counts["published"] == published + 2
    finally:
        node.destroy_node()


class BrokenObserve(HDBMethod):
    """A method with a bug in ``observe`` (not the ValueError of a state it refuses)."""

    def observe(self, state):
        raise IndexError("a bug")


def test_a_bug_the_recognition_thread_survives_turns_its_diagnostics_to_warn(context, tmp_path):
    """Kept silently before: /diagnostics stayed OK, and the exception was logged only at shutdown."""
    database = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(synthetic_demos(3))
    path = database.save(tmp_path / "m.hdb")
    node = RecogniserNode(
        start_worker=False, context=context, parameter_overrides=[Parameter("model_path", value=str(path))]
    )
    try:
        assert node.level()[0] == OK
        method = BrokenObserve(recognition=RecognitionConfig()).use(database)
        node.live.swap(replace(node.live.model, method=method))
        node.worker.start()
        for k in range(3):  # the first pose starts the stream, the next make states
            node.on_pose(pose(0.01 * k, 0.0, 0.0))
        wait_for(lambda: node.worker.failed, 10, "the worker to survive the bug")
        assert node.worker.alive  # the node's report of it (a throttled log line) raised nothing
        level, message = node.level()  # each batch of the three poses may fail: 1 or 2 exceptions
        survived = r"the recognition thread survived \d exceptions, the newest IndexError: a bug"
        assert level == WARN and re.fullmatch(survived, message)
    finally:
        node.destroy_node()


def trajectory(names, times, positions, velocities=None, sec=0) -> bytes:
    """Serialised, as the nodes' raw subscriptions receive it."""
    msg = JointTrajectory()
    msg.header.stamp.sec = sec
    msg.joint_names = names
    msg.points = [
        JointTrajectoryPoint(positions=list(p), velocities=[] if velocities is None else list(v))
        for p, v in zip(positions, velocities if velocities is not None else positions, strict=True)
    ]
    for point, t in zip(msg.points, times, strict=True):
        point.time_from_start.sec, point.time_from_start.nanosec = int(t), int((t % 1) * 1e9)
    return serialize_message(msg)


def test_the_synthesiser_and_the_robot_skip_what_they_cannot_use(context):
    synthesiser = SynthesiserNode(start_worker=False, context=context)
    robot = SimRobotNode(context=context)

    def on_path(msg):
        synthesiser.on_path(msg)
        assert synthesiser.worker.step()

    try:
        path = trajectory(["joint_1", "joint_2"], [0.0, 0.5, 1.0], np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]))
        on_path(path)  # no joint state yet: logged
        synthesiser.on_joint_state(JointState(name=["joint_1"], position=[0.0]))
        on_path(path)  # joint_2 missing: logged
        synthesiser.on_joint_state(JointState(name=["joint_1", "joint_1", "joint_2"], position=[0.0, 2.0, 0.0]))
        assert "names joint 'joint_1' more than once" in synthesiser.last_problem  # which is it? not used
        on_path(path)  # joint_2 still unknown: logged
        synthesiser.on_joint_state(JointState(name=["joint_2", "joint_1"], position=[0.0, 0.0]))
        on_path(trajectory(["joint_1", "joint_2"], [], np.zeros((0, 2))))  # no points: logged
        on_path(path[: len(path) // 2])  # truncated bytes: logged
        assert synthesiser.published == 0 and synthesiser.malformed == 2
        assert synthesiser.no_start == {"missing": 1, "joints missing": 2}
        on_path(path)
        assert synthesiser.published == 1
        # The robot refuses what a controller would refuse and keeps its place.
        robot.on_trajectory(trajectory(["joint_1"], [0.0, 1.0], np.zeros((2, 1))))
        robot.on_trajectory(trajectory(["joint_1", "joint_2"], [0.0, 0.0], np.zeros((2, 2))))
        robot.on_trajectory(trajectory(["joint_1", "joint_2"], [0.0, 1.0], np.zeros((2, 2)), np.ones((2, 2))))
        robot.on_trajectory(b"\x00\x01\x00\x00garbage")
        # One velocity for two joints, and an effort: decoded as no velocities, rejected as the
        # controller rejects them.
        stopped = np.array([[0.0, 0.0], [1.0, 1.0]])
        robot.on_trajectory(trajectory(["joint_1", "joint_2"], [0.0, 1.0], stopped, np.zeros((2, 1))))
        with_effort = JointTrajectory(joint_names=["joint_1", "joint_2"])
        with_effort.points = [JointTrajectoryPoint(positions=[0.0, 0.0], effort=[1.0, 1.0])]
        with_effort.points[0].time_from_start.sec = 1
        robot.on_trajectory(serialize_message(with_effort))
        assert robot.rejected == 6 and robot.follower.accepted == 0
        robot.on_trajectory(trajectory(["joint_2", "joint_1"], [0.0, 1.0], np.array([[0.0, 0.0], [1.0, 2.0]])))
        assert robot.follower.accepted == 1
    finally:
        synthesiser.destroy_node()
        robot.destroy_node()


class Warnings:
    """A logger that keeps the warnings it is given."""

    def __init__(self):
        self.lines = []

    def warning(self, text, **_):
        self.lines.append(text)

    def info(self, text, **_):
        pass


def test_the_synthesiser_warns_of_joints_without_a_speed_limit_at_start_and_when_the_limits_change(context):
    limited = [
        Parameter("limit_joint_names", value=["joint_1", "*"]),
        Parameter("position_min", value=[-1.0, -2.0]),
        Parameter("position_max", value=[1.0, 2.0]),
        Parameter("max_velocity", value=[2.0, 3.0]),
    ]
    synthesiser = SynthesiserNode(start_worker=False, context=context, parameter_overrides=limited)
    logger = Warnings()
    synthesiser.get_logger = lambda: logger
    try:
        synthesiser.warn_unlimited_speeds()
        assert logger.lines == []
        synthesiser.set_parameters([Parameter("max_velocity", value=[2.0, float("inf")])])
        (line,) = logger.lines
        assert line.startswith("no speed limit for * ('*': any joint not named; max_velocity inf)"), line
        assert "set max_velocity to the robot's limits" in line
        synthesiser.set_parameters([Parameter("output_period", value=0.02)])  # the limits as they were: not again
        assert len(logger.lines) == 1
    finally:
        synthesiser.destroy_node()


def test_the_synthesiser_warns_once_of_a_path_joint_that_no_limit_names_until_the_limits_change(context):
    """Limits naming joint_1 and no ``*`` leave joint_2 with none; only a path can say it exists."""
    named = [
        Parameter("limit_joint_names", value=["joint_1"]),
        Parameter("position_min", value=[-5.0]),
        Parameter("position_max", value=[5.0]),
        Parameter("max_velocity", value=[2.0]),
    ]
    synthesiser = SynthesiserNode(start_worker=False, context=context, parameter_overrides=named)
    logger = Warnings()
    synthesiser.get_logger = lambda: logger
    path = trajectory(["joint_1", "joint_2"], [0.0, 0.5, 1.0], np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 0.0]]))

    def said() -> list[str]:
        synthesiser.on_joint_state(JointState(name=["joint_1", "joint_2"], position=[0.0, 0.0]))
        synthesiser.on_path(path)
        assert synthesiser.worker.step()
        return [line for line in logger.lines if line.startswith("no limits for")]

    try:
        synthesiser.warn_unlimited_speeds()
        assert logger.lines == []  # every entry is limited: nothing to say before a path names joint_2
        (line,) = said()
        assert line.startswith("no limits for joint_2: not in limit_joint_names, which has no '*' entry"), line
        assert len(said()) == 1 and synthesiser.published == 2  # said once; the paths are still synthesised
        synthesiser.set_parameters([Parameter("output_period", value=0.02)])
        assert len(said()) == 1  # the limits as they were: not again
        synthesiser.set_parameters([Parameter("max_velocity", value=[3.0])])
        assert len(said()) == 2  # new limits, still without joint_2: said again
        synthesiser.set_parameters(
            [
                Parameter("limit_joint_names", value=["joint_1", "*"]),
                Parameter("position_min", value=[-5.0, -5.0]),
                Parameter("position_max", value=[5.0, 5.0]),
                Parameter("max_velocity", value=[3.0, 3.0]),
            ]
        )
        assert len(said()) == 2  # '*' covers joint_2
    finally:
        synthesiser.destroy_node()


class Recorded:
    """Stands in for a publisher: keeps what is published."""

    def __init__(self):
        self.messages = []

    def publish(self, message):
        self.messages.append(message)


def status_values(node) -> dict[str, str]:
    """The values of the node's /diagnostics status, published now (into a ``Recorded``)."""
    node.diagnostics_pub = Recorded()
    node.publish_diagnostics()
    (status,) = node.diagnostics_pub.messages[-1].status
    return {kv.key: kv.value for kv in status.values}


def test_the_synthesiser_warns_on_diagnostics_while_fresh_joint_states_give_no_start(context):
    """Joint states lacking the path's joints (or NaN) refused every path while the status said OK."""
    synthesiser = SynthesiserNode(start_worker=False, context=context)
    synthesiser.diagnostics_pub = Recorded()
    path = trajectory(["joint_1", "joint_2"], [0.0, 0.5, 1.0], np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 0.0]]))

    def status_after(joint_state: JointState):
        synthesiser.on_joint_state(joint_state)
        synthesiser.on_path(path)
        assert synthesiser.worker.step()
        synthesiser.publish_diagnostics()
        (status,) = synthesiser.diagnostics_pub.messages[-1].status
        return status.level, status.message

    try:
        level, message = status_after(JointState(name=["joint_1"], position=[0.0]))
        assert level == WARN and message.startswith("no trajectory from an unknown start: joint_states does not give")
        assert synthesiser.no_start == {"joints missing": 1}
        assert status_after(JointState(name=["joint_1", "joint_2"], position=[0.0, 0.0])) == (OK, "synthesising")
        assert synthesiser.published == 1
    finally:
        synthesiser.destroy_node()


def test_a_joint_state_measured_long_ago_is_stale_however_late_it_arrives(context):
    synthesiser = SynthesiserNode(start_worker=False, context=context)
    path = trajectory(["joint_1", "joint_2"], [0.0, 0.5, 1.0], np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]))

    def joint_state(seconds_ago: float) -> JointState:
        msg = JointState(name=["joint_1", "joint_2"], position=[0.0, 0.0])
        sec, nanosec = divmod(synthesiser.get_clock().now().nanoseconds - int(seconds_ago * 1e9), 10**9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        return msg

    try:
        synthesiser.on_joint_state(joint_state(2.0))  # handed on late by a stalled process
        synthesiser.on_path(path)
        assert synthesiser.worker.step()
        assert synthesiser.published == 0 and synthesiser.no_start == {"stale": 1}
        assert "was stamped 2.0" in synthesiser.last_problem
        synthesiser.on_joint_state(joint_state(0.01))
        synthesiser.on_path(path)
        assert synthesiser.worker.step() and synthesiser.published == 1
        synthesiser.on_joint_state(joint_state(86400.0))  # another clock (a bag replayed as recorded): arrival counts
        synthesiser.on_path(path)
        assert synthesiser.worker.step() and synthesiser.published == 2
    finally:
        synthesiser.destroy_node()


def answering_recogniser(context, tmp_path) -> RecogniserNode:
    """A recogniser (worker not started) with a small model and no confidence check: every
    window update is answered."""
    HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(synthetic_demos(3)).save(
        tmp_path / "m.hdb"
    )
    return RecogniserNode(
        start_worker=False,
        context=context,
        parameter_overrides=[Parameter("model_path", value=str(tmp_path / "m.hdb")), Parameter("max_cost", value=0.0)],
    )


def test_a_parameter_change_while_an_announced_model_loads_reloads_that_model_not_the_one_in_use(context, tmp_path):
    """Reloading the model in use superseded the announced one's load: the node stayed on the old
    model with /diagnostics OK, and the announcement, latched, was never sent again."""
    node = answering_recogniser(context, tmp_path)
    announced = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=3)).fit(synthetic_demos(4))
    announced.save(tmp_path / "announced.hdb")
    try:
        assert node.model_in_use == str(tmp_path / "m.hdb")
        node.on_model(String(data=str(tmp_path / "announced.hdb")))
        node.loader.submit(lambda: None).result(timeout=10)  # hashed, and its load asked for (one thread)
        assert node.set_parameters([Parameter("window", value=5)])[0].successful
        node.loading.result(timeout=10)
        node.take_loaded()
        assert node.model_in_use == str(tmp_path / "announced.hdb") and node.live.model.window == 5
        assert node.level()[0] == OK
        node.on_model(String(data=str(tmp_path / "missing.hdb")))  # refused: the one in use is kept, said
        node.loader.submit(lambda: None).result(timeout=10)
        level, message = node.level()
        assert level == WARN and message.startswith(f"using {tmp_path / 'announced.hdb'}, a newer model or"), message
    finally:
        node.destroy_node()


def test_an_answer_made_while_the_context_shuts_down_is_counted_unsent(tmp_path):
    with ros_context() as context:
        node = answering_recogniser(context, tmp_path)
        try:
            for k in range(10):
                node.on_pose(pose(0.01 * k, 0.1 * k, 0.0))
                node.worker.step()
            assert node.counts["published"] > 0 and node.counts["unsent"] == 0
            published = node.counts["published"]

            class ShutDownAfterSending:  # Ctrl-C right after the answer went out, before the human path
                def __init__(self, publisher):
                    self.publisher = publisher

                def publish(self, message):
                    self.publisher.publish(message)
                    rclpy.try_shutdown(context=context)

            node.path_pub = ShutDownAfterSending(node.path_pub)
            node.on_pose(pose(0.1, 1.0, 0.0))
            node.worker.step()  # the human path and the diagnostics fail to publish: not sent, no error
            assert node.counts["published"] == published + 1 and node.counts["unsent"] == 0
            node.on_pose(pose(0.11, 1.1, 0.0))
            node.worker.step()  # the next answer cannot go out at all: counted unsent
            assert node.counts["published"] == published + 1 and node.counts["unsent"] == 1
            assert status_values(node)["unsent_shutting_down"] == "1"  # as the synthesiser's (it had none)
        finally:
            node.destroy_node()


class FailingNode(Node):
    """A node whose timer raises as rclpy does when the context is shut down during a take."""

    def __init__(self, shut_down_first: bool) -> None:
        super().__init__("hdb_failing")
        self.shut_down_first = shut_down_first
        self.create_timer(0.001, self.fail)

    def fail(self) -> None:
        if self.shut_down_first:
            rclpy.try_shutdown()  # Ctrl-C, in the middle of the executor's work
        raise RuntimeError("Unable to convert call argument '0' to Python object")


class FreezeProbe(Node):
    """A node that records, once spinning, whether what it made at start-up was frozen."""

    def __init__(self) -> None:
        super().__init__("hdb_freeze_probe")
        self.made_at_start = [object() for _ in range(3)]  # tracked: a list
        self.frozen = None
        self.create_timer(0.001, self.look)

    def look(self) -> None:
        self.frozen = gc.get_freeze_count()
        rclpy.try_shutdown()


@pytest.fixture
def own_domain(domain, monkeypatch):
    """``spin`` makes the default context from the environment: on this test's own domain, not on 0."""
    use_discovery_profile()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))


def test_spin_freezes_what_start_up_made_out_of_the_garbage_collector(own_domain):
    nodes = []

    def make():
        nodes.append(FreezeProbe())
        return nodes[0]

    try:
        assert spin(make) == 0
        assert nodes[0].frozen is not None and nodes[0].frozen > 1000  # the imports and the node, not a handful
        assert not any(o is nodes[0].made_at_start for o in gc.get_objects())  # frozen: out of every generation
    finally:
        gc.unfreeze()


def test_spin_stops_cleanly_when_the_context_shuts_down_under_the_executor(own_domain):
    assert spin(lambda: FailingNode(shut_down_first=True)) == 0
    with pytest.raises(RuntimeError, match="Unable to convert"):  # the same error while running: a bug, raised
        spin(lambda: FailingNode(shut_down_first=False))


def test_a_model_load_stopped_while_its_method_fits_ends_cancelled_and_makes_no_model(tmp_path, monkeypatch):
    """A file already read, then the fit: before, a stop waited for the whole fit (a quadratic one)."""
    path = HierarchicalDatabase().fit(load_pair("GShape:JShape")[:6]).save(tmp_path / "gj.hdb")
    fitting = []
    original = HDBTrackMethod._noise_by_phase

    def noted(self, *args, **kwargs):
        fitting.append(None)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(HDBTrackMethod, "_noise_by_phase", noted)
    with pytest.raises(Cancelled, match="fitting hdb_track's noise levels stopped"):
        load_model(str(path), "hdb_track", RecognitionConfig(), stop=lambda: bool(fitting))
    assert len(fitting) == 1  # the read was whole (not "the model read stopped"), the fit cut
    model, _ = load_model(str(path), "hdb_track", RecognitionConfig(), stop=lambda: False)
    assert model.method.name == "hdb_track"
