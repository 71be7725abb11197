"""Which model a recogniser's window must fit: the one it will run on once a change takes effect.

Two models of the same reaches, one sampled four times more coarsely: its demonstrations have a
quarter of the states, so a window between the two lengths fits the long model only.
"""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterEvent
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events
from sensor_msgs.msg import JointState

from hdb_collab.core import DatabaseConfig, Demonstration, HierarchicalDatabase
from hdb_collab.live.processes import ProcessGroup, node_command
from hdb_collab.nodes.recogniser import RecogniserNode
from test.conftest import ros_context, synthetic_demos
from test.nodes.conftest import log_count, wait_for_log
from test.nodes.test_model_announcements import announce, settle
from test.reliability.driver import Driver


def reaches(path: Path, step: int) -> tuple[str, int]:
    """A small model of the synthetic reaches with every ``step``-th sample kept, saved at ``path``,
    and its longest demonstration in states."""
    demos = [
        Demonstration.from_positions(
            d.name, d.human_positions[::step], d.robot_positions[::step], d.period * step, d.human_axes, d.joint_names
        )
        for d in synthetic_demos(3)
    ]
    database = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(demos)
    return str(database.save(path)), int(np.diff(database.offsets).max())


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, tuple[str, int]]:
    folder = tmp_path_factory.mktemp("models")
    made = {"long": reaches(folder / "long.hdb", 1), "short": reaches(folder / "short.hdb", 4)}
    assert made["short"][1] + 10 < made["long"][1], made
    return made


class ParameterEvents:
    """The recogniser's parameter changes as published on ``/parameter_events`` (what ``ros2 param``
    and every other client sees), newest last."""

    def __init__(self, driver: Driver) -> None:
        self.driver, self.lock, self.changes = driver, threading.Lock(), []
        self.subscription = driver.node.create_subscription(
            ParameterEvent, "/parameter_events", self.on_event, qos_profile_parameter_events
        )

    def on_event(self, event: ParameterEvent) -> None:
        if event.node == "/hdb_recogniser" and event.changed_parameters:
            with self.lock:
                self.changes.append({p.name: parameter_value_to_python(p.value) for p in event.changed_parameters})

    def wait_for(self, values: dict[str, object], what: str) -> None:
        def seen() -> bool:
            with self.lock:
                return any(values.items() <= change.items() for change in self.changes)

        self.driver.wait_for(seen, 30, what)

    def wait_for_publisher(self) -> None:
        self.driver.wait_for(lambda: self.subscription.get_publisher_count() > 0, 30, "the recogniser's events")


def start(group: ProcessGroup, *values: str) -> None:
    arguments = [a for value in values for a in ("-p", value)]
    group.start("hdb_recogniser", node_command("recogniser", "--ros-args", *arguments))
    wait_for_log(group, "hdb_recogniser", "ready: model")


def level(driver: Driver, since: int) -> tuple[bytes, str] | None:
    """The recogniser's newest diagnostics level since ``since``, and the model its message names last."""
    status = driver.status("hdb_recogniser", since)
    return None if status is None else (status.level, re.findall(r"/\S+\.hdb", status.message)[-1])


def too_long(window: int, longest: int) -> str:
    return re.escape(f"window {window} is longer than the model's longest demonstration, {longest} states")


# --- a model_path and a window changed together ------------------------------------------------


def test_a_window_too_long_for_the_model_in_use_is_taken_with_the_model_path_it_fits(models, group, domain):
    """The window was checked against the model in use: refused, though the model it came with takes it."""
    (short, _), (long, longest) = models["short"], models["long"]
    start(group, f"model_path:={short}")
    with Driver(domain) as driver:
        results = driver.set_parameters("hdb_recogniser", {"model_path": long, "window": longest})
        assert all(result.successful for result in results), [result.reason for result in results]
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(long)} ")
        assert "model refused" not in group.log("hdb_recogniser")


def test_a_window_too_long_for_the_new_model_path_is_refused_once_it_is_loaded_and_both_set_back(models, group, domain):
    """The window was checked against the model in use and taken: the new model refused it as it was
    loaded, the old one stayed in use with its window, and the parameters named the refused pair."""
    (short, shortest), (long, _) = models["short"], models["long"]
    window = shortest + 5
    start(group, f"model_path:={long}")
    with Driver(domain) as driver:
        events = ParameterEvents(driver)
        events.wait_for_publisher()
        results = driver.set_parameters("hdb_recogniser", {"model_path": short, "window": window})
        assert all(result.successful for result in results), [result.reason for result in results]  # the load decides
        wait_for_log(
            group, "hdb_recogniser", rf"model refused \(keeping {re.escape(long)}\): .*{too_long(window, shortest)}"
        )
        events.wait_for({"model_path": long, "window": 4}, "the parameters set back")
        wait_for_log(
            group,
            "hdb_recogniser",
            re.escape(f"parameter change set back to model_path '{long}', window 4 (those of {long}, in use):"),
        )
        _, values = driver.wait_for_status("hdb_recogniser", lambda v: "model" in v, driver.now_ns())
        assert values["model"] == long, values
        assert log_count(group, "hdb_recogniser", "using model") == 1  # the old model was not reloaded
        named = rf"\(keeping {re.escape(long)}\): {re.escape(short)}: {too_long(window, shortest)}"
        assert log_count(group, "hdb_recogniser", named) == 1  # the refusal names the model that refused
        # The window set back is in force: model_path alone now loads the short model with it.
        (result,) = driver.set_parameters("hdb_recogniser", {"model_path": short})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(short)} ")


# --- an announced model refused for the window --------------------------------------------------


def test_an_announced_model_refused_for_the_window_is_loaded_once_the_window_fits_it(models, group, domain):
    """It was never tried again: lowering the window reloaded the model in use only."""
    (short, shortest), (long, _) = models["short"], models["long"]
    window = shortest + 10
    start(group, f"model_path:={long}", f"window:={window}")
    with Driver(domain) as driver:
        driver.wait_for_subscribers(driver.model_pub)
        driver.announce(short)
        keeping = rf"model refused \(keeping {re.escape(long)}\): .*"
        wait_for_log(group, "hdb_recogniser", keeping + too_long(window, shortest))
        # Still too long for it: tried, refused again, and the model in use takes the window instead.
        (result,) = driver.set_parameters("hdb_recogniser", {"window": window - 5})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", keeping + too_long(window - 5, shortest))
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(long)} ", count=2)
        assert log_count(group, "hdb_recogniser", re.escape("the parameter change goes to")) == 1
        since = driver.now_ns()
        driver.wait_for(lambda: level(driver, since) == (DiagnosticStatus.WARN, short), 10, "WARN: the newer refused")
        (result,) = driver.set_parameters("hdb_recogniser", {"window": shortest})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(short)} ")
        since = driver.now_ns()
        driver.wait_for(lambda: level(driver, since) == (DiagnosticStatus.OK, short), 10, "OK: the newest in use")


def test_without_a_model_an_announced_one_refused_for_the_window_is_loaded_once_the_window_fits_it(
    models, group, domain
):
    """With no model in use nothing was reloaded at all: the node stayed without a model."""
    short, shortest = models["short"]
    start(group, f"window:={shortest + 10}")
    with Driver(domain) as driver:
        driver.wait_for_subscribers(driver.model_pub)
        driver.announce(short)
        waiting = r"model refused \(no model in use, waiting for an announcement\): .*"
        wait_for_log(group, "hdb_recogniser", waiting + too_long(shortest + 10, shortest))
        (result,) = driver.set_parameters("hdb_recogniser", {"window": shortest})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(short)} ")


def test_an_announced_model_refused_as_corrupt_is_loaded_when_announced_again_once_fixed(
    models, group, domain, tmp_path
):
    """Not a defect before: the announcement is hashed again, and the fixed file differs from both the
    refused one and the model in use (checked so that it stays so)."""
    (short, _), (long, _) = models["short"], models["long"]
    announced = tmp_path / "announced.hdb"
    good = Path(short).read_bytes()
    announced.write_bytes(good[: len(good) // 2])
    start(group, f"model_path:={long}")
    with Driver(domain) as driver:
        driver.wait_for_subscribers(driver.model_pub)
        driver.announce(str(announced))
        wait_for_log(group, "hdb_recogniser", rf"model refused \(keeping {re.escape(long)}\): .*truncated or corrupt")
        announced.write_bytes(good)
        driver.announce(str(announced))
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(str(announced))} ")


# --- a model refused for the robot's joints, tried again -------------------------------------------


@pytest.mark.parametrize("announced", [False, True], ids=["model_path", "announced"])
def test_a_model_refused_for_the_robots_joints_is_loaded_once_robot_joint_names_has_them(
    models, group, domain, announced
):
    """The joints were checked at the load alone: naming the robot's joints right afterwards loaded
    nothing, and the node stayed without a model."""
    short, _ = models["short"]
    start(group, *([] if announced else [f"model_path:={short}"]), "robot_joint_names:=[j1, wrist]")
    with Driver(domain) as driver:
        if announced:
            driver.wait_for_subscribers(driver.model_pub)
            driver.announce(short)
        waiting = r"model refused \(no model in use, waiting for an announcement\): .*"
        wait_for_log(group, "hdb_recogniser", waiting + re.escape("the robot has ['j1', 'wrist'] (no ['j2'])"))
        (result,) = driver.set_parameters("hdb_recogniser", {"robot_joint_names": ["j1", "j2", "wrist"]})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(short)} ")


def test_a_model_refused_for_the_joints_heard_is_loaded_once_joint_states_brings_them(models, group, domain):
    """With robot_joint_names empty the robot's joints are those heard on joint_states so far: a model
    refused for them was not tried again when a joint was first heard (a gripper publishing apart)."""
    (short, _), (long, _) = models["short"], models["long"]
    start(group, f"model_path:={long}")
    with Driver(domain) as driver:
        driver.keep_joints(["j1", "wrist"], [0.0, 0.0])  # until heard: one sent as the topics match is lost
        wait_for_log(group, "hdb_recogniser", re.escape("joint_states names ['j1', 'wrist'], the model in use is"))
        driver.wait_for_subscribers(driver.model_pub)
        driver.announce(short)
        keeping = rf"model refused \(keeping {re.escape(long)}\): .*"
        wait_for_log(group, "hdb_recogniser", keeping + re.escape("the robot has ['j1', 'wrist'] (no ['j2'])"))
        driver.keep_joints(["j2"], [0.0])
        wait_for_log(group, "hdb_recogniser", f"using model {re.escape(short)} ")
        driver.keep_joints(None)


# --- a refused change set back on the executor -------------------------------------------------------


@pytest.fixture
def in_process(models, tmp_path):
    """A recogniser in this process on the long model, its worker not started (loads are taken in by
    ``settle``, where the worker would), an executor to spin it, and a file that is no model."""
    broken = tmp_path / "broken.hdb"
    broken.write_bytes(b"not a model")
    with ros_context() as context:
        node = RecogniserNode(
            start_worker=False, context=context, parameter_overrides=[Parameter("model_path", value=models["long"][0])]
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            yield node, executor, str(broken)
        finally:
            executor.shutdown()
            node.destroy_node()


def spin_until(executor: SingleThreadedExecutor, done, seconds: float) -> None:
    """Spin ``executor`` until ``done()`` or for ``seconds`` (other callbacks, a timer, may come first)."""
    deadline = time.monotonic() + seconds
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def test_a_refused_change_is_set_back_by_the_executor_not_by_the_thread_that_refused_its_model(in_process, models):
    node, executor, broken = in_process
    long = models["long"][0]
    assert node.set_parameters([Parameter("model_path", value=broken)])[0].successful
    settle(node)  # refused: the worker asks for the set-back
    assert node.last_refusal.startswith(f"model file {broken} is not an hdb_collab model"), node.last_refusal
    assert node.get_parameter("model_path").value == broken  # the worker changed no parameter
    assert node.model_path == long and node.settings() == node.settings_in_use  # but loads go back at once
    spin_until(executor, lambda: node.get_parameter("model_path").value == long, 10)
    assert node.get_parameter("model_path").value == long and node.model_path == long
    assert node.model_in_use == long and node.loading is None


def test_a_change_made_as_a_refused_one_is_set_back_keeps_its_value_and_loads_with_the_rest_set_back(
    in_process, models
):
    """The worker refused the broken model while the executor was making a newer change (of the window):
    the set-back, on the worker thread, put the window back with the model_path, and the node then loaded
    the model in use with the newer window, which no parameter named (``ros2 param get`` said 4). Now the
    set-back is made on the executor, before the newer change loads: the model_path goes back, the newer
    window stays, and the node loads what the parameters say."""
    node, executor, broken = in_process
    long = models["long"][0]
    assert node.set_parameters([Parameter("model_path", value=broken)])[0].successful

    def worker_refuses_now(parameters):  # the newest post-set callback runs first: before the change's apply
        settle(node)

    node.add_post_set_parameters_callback(worker_refuses_now)
    assert node.set_parameters([Parameter("window", value=6)])[0].successful
    node.remove_post_set_parameters_callback(worker_refuses_now)
    assert node.get_parameter("model_path").value == long and node.get_parameter("window").value == 6
    assert node.model_path == long and node.config.window == 6
    assert node.loading_path == long and node.loading_parameters["window"] == 6  # the reload of the newer window
    settle(node)
    assert node.model_in_use == long and node.settings_in_use[1].window == 6
    assert node.parameters_in_use["model_path"] == long and node.parameters_in_use["window"] == 6
    spin_until(executor, lambda: False, 0.5)  # the signal of the set-back already made: nothing more is set back
    assert node.get_parameter("model_path").value == long and node.get_parameter("window").value == 6


def test_a_joint_first_heard_tries_again_a_model_refused_for_the_joints_not_one_refused_for_the_window(
    in_process, models
):
    """Hearing a joint cannot make a window fit: the model refused for it was loaded again and refused
    again, one more error line for nothing, at every joint first heard."""
    node, _, _ = in_process
    (short, shortest), (long, _) = models["short"], models["long"]
    assert node.set_parameters([Parameter("window", value=shortest + 5)])[0].successful
    settle(node)  # the long model reloaded with the window, which fits it
    announce(node, short)
    settle(node)
    assert node.model_in_use == long and node.refused_load == (short, True, False), node.refused_load
    state = JointState(name=["j1", "j2", "gripper"], position=[0.0, 0.0, 0.0])
    state.header.stamp = node.get_clock().now().to_msg()
    node.on_joint_state(state)
    assert node.joints_heard == 3 and node.loading is None  # nothing tried again
    assert node.set_parameters([Parameter("window", value=shortest)])[0].successful  # the window now fits it
    assert node.loading_path == short
    settle(node)
    assert node.model_in_use == short
