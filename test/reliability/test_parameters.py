"""Invalid parameters: refused at start (the node exits with the reason) and at runtime (through the service)."""

from __future__ import annotations

import array
import re

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter

from hdb_collab.core import HierarchicalDatabase
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from hdb_collab.nodes.recogniser import RecogniserNode
from hdb_collab.nodes.sim_robot import SimRobotNode
from hdb_collab.nodes.synthesiser import SynthesiserNode
from test.nodes.conftest import BAGS, wait_for_log
from test.reliability.driver import Driver

RATE_RANGE = "rate must be between 1/86400 Hz (one a day) and 1000 Hz (one a millisecond)"
PERIOD_RANGE = "must be between 0.001 s and 86400 s (1 ms to one day)"
AT_START = {
    "recogniser window < 1": ("recogniser", ["window:=0"], "window must be at least 1, got 0"),
    "recogniser unknown solver": ("recogniser", ["solver:=magic"], "unknown solver 'magic'"),
    "recogniser start_level < 1": ("recogniser", ["start_level:=0"], "start_level must be at least 1"),
    "recogniser negative cut_off": ("recogniser", ["cut_off:=-1.0"], "cut_off must be finite and non-negative"),
    "recogniser max_pose_gap not positive": ("recogniser", ["max_pose_gap:=0.0"], "max_pose_gap must be positive"),
    "recogniser unknown method": ("recogniser", ["method:=nope"], "method 'nope' is not registered"),
    "recogniser method option out of range": (
        "recogniser",
        ["method:=hdb_track", "method_options:=[blend_tasks=0]"],
        "blend_tasks must be at least 1, got 0",
    ),
    # ROS reads the list as YAML: an unquoted tuple arrives split at its commas (rcl itself refuses
    # the pieces when some read as numbers), a quoted one whole
    "recogniser method option split at its commas": (
        "recogniser",
        ["method:=hdb_track", "method_options:=[pace_bounds=(0.5, 2.0)]"],
        "'pace_bounds=(0.5': expected a value of type tuple (split at a comma? quote each option",
    ),
    "recogniser method option split into numbers": (
        "recogniser",
        ["method:=hdb_track", "method_options:=[step_log_probs=(-0.5, 0.0, -0.5)]"],
        "Sequence should be of same type",
    ),
    "recogniser quoted method option, validated whole": (
        "recogniser",
        ["method:=hdb_track", "method_options:=['step_log_probs=(-0.5, 0.0)']"],
        "step_log_probs must be three finite log-probabilities, got (-0.5, 0.0)",
    ),
    "recogniser negative max_cost": ("recogniser", ["max_cost:=-1.0"], "max_cost must be non-negative"),
    "recogniser task confidence over 1": (
        "recogniser",
        ["task_min_confidence:=1.5"],
        "task_min_confidence must be in [0, 1]",
    ),
    "recogniser wrong type": ("recogniser", ["window:=four"], "'window' to 'four' of type 'STRING', expecting type"),
    "synthesiser unparseable value": (
        "synthesiser",
        ["limit_joint_names:=[*]"],  # * is a YAML alias: rcl cannot parse the override
        "cannot start: failed to initialize rcl: Couldn't parse parameter override rule",
    ),
    "synthesiser negative period": ("synthesiser", ["output_period:=-0.05"], "output_period must be positive"),
    "synthesiser limits of the wrong length": (
        "synthesiser",
        ["limit_joint_names:=[joint_1, joint_2]", "position_min:=[0.0]"],
        "position_min has 1 values for 2 limit joint names",
    ),
    "synthesiser non-positive speed limit": (
        "synthesiser",
        ["max_velocity:=[-1.0]"],
        "max_velocity must be positive",
    ),
    "synthesiser unknown limit mode": ("synthesiser", ["limit_mode:=ignore"], "limit_mode must be one of"),
    "synthesiser negative publish period": (
        "synthesiser",
        ["min_publish_period:=-1.0"],
        "min_publish_period must be finite and non-negative",
    ),
    "synthesiser zero joint-state age": ("synthesiser", ["max_joint_state_age:=0.0"], "max_joint_state_age must be"),
    "synthesiser too many points a trajectory": (
        "synthesiser",
        ["output_period:=0.0001"],
        "max_path_duration / output_period allows 600000 points a trajectory, more than 100000",
    ),
    "sim robot negative rate": ("sim_robot", ["rate:=-1.0"], f"{RATE_RANGE}, got -1.0"),
    # rclpy's create_timer raised a TypeError traceback for a period past int64 nanoseconds; a rate
    # of 1e9 spun a core at 100 %; an infinite one was refused as not positive
    "sim robot rate too low for a timer": ("sim_robot", ["rate:=1e-12"], f"{RATE_RANGE}, got 1e-12"),
    "sim robot rate too high": ("sim_robot", ["rate:=1e9"], f"{RATE_RANGE}, got 1000000000.0"),
    "sim robot infinite rate": ("sim_robot", ["rate:=.inf"], f"{RATE_RANGE}, got inf"),
    "recogniser diagnostics period too long": (
        "recogniser",
        ["diagnostics_period:=1e12"],
        f"diagnostics_period {PERIOD_RANGE}, got 1000000000000.0",
    ),
    "synthesiser diagnostics period too short": (
        "synthesiser",
        ["diagnostics_period:=1e-300"],
        f"diagnostics_period {PERIOD_RANGE}, got 1e-300",
    ),
    # ROS reads [] as a parameter of no type: it is the empty list, refused where entries are needed
    # (before: a TypeError traceback in the builder, "The parameter ... is not initialized" elsewhere)
    "builder no demonstrations": ("builder", ["demonstrations:=[]"], "parameter demonstrations is empty"),
    "builder no human axes": (
        "builder",
        ["human_axes:=[]"],
        "human_axes: human axes must be distinct names among ['x', 'y', 'z'], got []",
    ),
    "synthesiser no speed limit for its limit joint": (
        "synthesiser",
        ["max_velocity:=[]"],
        "max_velocity has 0 values for 1 limit joint names ['*']",
    ),
    "sim robot no joints": ("sim_robot", ["joint_names:=[]"], "joint_names must be distinct non-empty names, got []"),
    "sim robot no start positions": (
        "sim_robot",
        ["initial_positions:=[]"],
        "initial_positions must be one finite value, or one per joint of ['joint_1', 'joint_2'], got []",
    ),
    "sim robot start of the wrong length": (
        "sim_robot",
        ["initial_positions:=[0.0, 1.0, 2.0]"],
        "initial_positions must be one finite value, or one per joint",
    ),
    "sim robot repeated joint": ("sim_robot", ["joint_names:=[a, b, a]"], "'a' is named twice in ['a', 'b', 'a']"),
    "builder repeated axis": ("builder", ["human_axes:=[x, z, x]"], "'x' twice in ['x', 'z', 'x']"),
    "builder min_node_size < 2": ("builder", ["min_node_size:=1"], "min_node_size must be at least 2"),
    "builder negative sample period": ("builder", ["sample_period:=-0.01"], "sample_period must be finite"),
    "builder unknown axis": ("builder", ["human_axes:=[x, q]"], "human axes must be distinct names"),
    "builder uncovered share of 1": ("builder", ["max_uncovered_share:=1.0"], "max_uncovered_share must be in [0, 1)"),
    "builder negative stream gap": ("builder", ["max_stream_gap:=-0.5"], "max_stream_gap must be finite"),
}


def test_invalid_parameters_at_start_are_refused_with_the_reason(tmp_path, tally):
    names = list(AT_START)
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group:
        for batch in range(0, len(names), 6):  # a few at a time: the machine has 2 cores
            started = names[batch : batch + 6]
            for k, name in enumerate(started):
                module, values, _ = AT_START[name]
                arguments = [a for value in values for a in ("-p", value)]
                group.start(f"p{batch + k}", node_command(module, "--ros-args", *arguments))
            for k, name in enumerate(started):
                child = group.children[f"p{batch + k}"]
                code = child.wait(120)
                log = group.log(f"p{batch + k}", 40)
                assert code == 1, f"{name}: exit {code}\n{log}"
                assert AT_START[name][2] in log, f"{name}:\n{log}"
                assert "Traceback" not in log, f"{name}:\n{log}"
                tally.bad_input(f"parameter at start: {name}")


def test_a_parameter_the_node_does_not_have_is_named_and_the_node_runs_on(tmp_path, tally):
    """ROS ignores an override nobody declares: a typo or a renamed parameter (``max_gap``, now
    ``max_pose_gap``) would leave the default in force without a word."""
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group:
        arguments = ["-p", "max_gap:=5.0", "-p", "rate:=50.0", "-p", "rat:=5.0"]
        group.start("hdb_sim_robot", node_command("sim_robot", "--ros-args", *arguments))
        wait_for_log(group, "hdb_sim_robot", re.escape("ready: joints ['joint_1', 'joint_2'] at [0.0, 0.0], 50.0 Hz"))
        wait_for_log(group, "hdb_sim_robot", re.escape("ignored parameter(s) max_gap, rat: hdb_sim_robot has no such"))
        assert group.children["hdb_sim_robot"].poll() is None
    tally.bad_input("parameter the node does not have")


def test_an_integer_for_a_floating_point_parameter_is_read_as_that_float(tmp_path):
    """ROS itself refuses ``rate:=50`` for a parameter declared 50.0 as the wrong type."""
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group:
        arguments = ["-p", "rate:=40", "-p", "initial_positions:=[1, -2]"]
        group.start("hdb_sim_robot", node_command("sim_robot", "--ros-args", *arguments))
        wait_for_log(group, "hdb_sim_robot", re.escape("ready: joints ['joint_1', 'joint_2'] at [1.0, -2.0], 40.0 Hz"))
        assert group.children["hdb_sim_robot"].poll() is None


def test_an_empty_list_is_the_empty_list_with_the_meaning_documented(gshape, tmp_path, tally):
    """ROS reads ``[]`` (on the command line or in a params file) as a parameter of no type: the
    builder raised a TypeError traceback, the other nodes ended with "The parameter ... is not
    initialized"; only ``['']`` gave the empty meanings the README documents."""
    training = BAGS / "GShape_JShape"
    params = tmp_path / "builder.yaml"
    params.write_text("/**/hdb_builder:\n  ros__parameters:\n    joint_names: []\n")
    build = [f"demonstrations:=[{training}/demo_0, {training}/demo_1]", "max_levels:=4", "kmeans_restarts:=1"]
    started = {
        # empty: the joints the bags have; from the command line and from a params file
        "builder -p": ("builder", [*build, "joint_names:=[]", f"output:={tmp_path / 'a.hdb'}"], []),
        "builder params file": ("builder", [*build, f"output:={tmp_path / 'b.hdb'}"], ["--params-file", str(params)]),
        # empty: the joints on joint_states; the method's defaults
        "recogniser": (
            "recogniser",
            [f"model_path:={gshape.model}", "robot_joint_names:=[]", "method_options:=[]"],
            [],
        ),
        # four empty limit lists: no limits at all
        "synthesiser": (
            "synthesiser",
            ["limit_joint_names:=[]", "position_min:=[]", "position_max:=[]", "max_velocity:=[]"],
            [],
        ),
    }
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group:
        for name, (module, values, extra) in started.items():
            arguments = [a for value in values for a in ("-p", value)]
            group.start(name, node_command(module, "--ros-args", *arguments, *extra))
        wait_for_log(group, "recogniser", re.escape(f"ready: model {gshape.model}"))
        wait_for_log(group, "synthesiser", re.escape("ready: limits JointLimits(joint_names=(), position_min=()"))
        for name in ("builder -p", "builder params file"):
            code = group.children[name].wait(120)
            assert code == 0, f"{name}: exit {code}\n{group.log(name, 40)}"
            assert "built " in group.log(name, 40)
        for name in started:
            assert "Traceback" not in group.log(name, 60) and "not initialized" not in group.log(name, 60), name
            tally.bad_input(f"parameter at start: [] for {name}")
    for model in ("a.hdb", "b.hdb"):
        assert HierarchicalDatabase.load(tmp_path / model).joint_names == ("joint_1", "joint_2")


def test_an_empty_list_at_start_or_at_runtime_is_the_empty_list_of_its_parameter(domain, tally):
    """At start ``[]`` arrives with no type; at runtime as an empty array of some other type (rclpy
    sends ``[]`` as a byte array, ``ros2 param set`` as a bool array), refused as the wrong type."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)  # nothing is spun
    recogniser = RecogniserNode(
        start_worker=False,
        context=context,
        parameter_overrides=[Parameter("robot_joint_names"), Parameter("method_options")],  # no type: []
    )
    synthesiser = SynthesiserNode(start_worker=False, context=context)
    try:
        for name in ("robot_joint_names", "method_options"):
            assert recogniser.get_parameter(name).type_ == Parameter.Type.STRING_ARRAY
            assert recogniser.get_parameter(name).value == []
        assert recogniser.robot_joints() is None
        limits = ("limit_joint_names", "position_min", "position_max", "max_velocity")
        for kind in (Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY):
            result = synthesiser.set_parameters_atomically([Parameter(name, kind, []) for name in limits])
            assert result.successful, f"{kind}: {result.reason}"
            assert synthesiser.settings.safety.limits.joint_names == ()
            assert synthesiser.get_parameter("max_velocity").type_ == Parameter.Type.DOUBLE_ARRAY
            (result,) = synthesiser.set_parameters([Parameter("limit_joint_names", value=["*"])])  # lengths differ
            assert not result.successful and "position_min has 0 values for 1 limit joint names" in result.reason
        tally.bad_input("parameter at runtime: [] for the synthesiser's limits")
    finally:
        recogniser.destroy_node()
        synthesiser.destroy_node()
        rclpy.try_shutdown(context=context)


AT_RUNTIME = {
    "hdb_recogniser": {
        "window": (0, "window must be at least 1"),
        "solver": ("magic", "unknown solver 'magic'"),
        "max_pose_gap": (-0.2, "max_pose_gap must be positive"),
        "method": ("nope", "method 'nope' is not registered"),
        "method_options": (["blend_tasks=1"], "method hdb takes no method_options"),
        "low_confidence_action": ("panic", "low_confidence_action must be one of"),
        "hold_duration": (-1.0, "hold_duration must be positive"),
        "robot_joint_names": (["a", "a"], "robot_joint_names repeat a joint: 'a' in"),
        "pose_queue_depth": (10, "pose_queue_depth only take(s) effect at start"),
    },
    "hdb_synthesiser": {
        "output_period": (0.0, "output_period must be positive"),
        "position_min": ([0.0, 0.0], "position_min has 2 values for 1 limit joint names"),
        "limit_mode": ("ignore", "limit_mode must be one of"),
        "max_start_step": (-1.0, "max_start_step must be positive"),
        "max_joint_state_age": (-1.0, "max_joint_state_age must be positive"),
    },
    "hdb_sim_robot": {
        "rate": (0.0, RATE_RANGE),
        "joint_names": (["a", "b"], "joint_names only take(s) effect at start"),
    },
    "hdb_builder": {
        "max_levels": (3, "hdb_builder builds once, at start"),
    },
}
VALID = {
    "hdb_recogniser": {"window": 5},
    "hdb_synthesiser": {"max_velocity": [2]},  # integers for floating-point parameters: read as floats
    "hdb_sim_robot": {"rate": 50},
}


@pytest.fixture
def running(gshape, tmp_path):
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        group.start("hdb_recogniser", node_command("recogniser", "--ros-args", "-p", f"model_path:={gshape.model}"))
        group.start("hdb_synthesiser", node_command("synthesiser"))
        group.start("hdb_sim_robot", node_command("sim_robot"))
        training = BAGS / "GShape_JShape"
        group.start(
            "hdb_builder",
            node_command(
                "builder",
                "--ros-args",
                "-p",
                f"demonstrations:=[{training}/demo_0, {training}/demo_1]",
                "-p",
                f"output:={tmp_path / 'm.hdb'}",
                "-p",
                "keep_alive:=true",
                "-p",
                "max_levels:=4",
                "-p",
                "kmeans_restarts:=1",
            ),
        )
        for name in ("hdb_recogniser", "hdb_synthesiser", "hdb_sim_robot"):
            wait_for_log(group, name, "ready")
        wait_for_log(group, "hdb_builder", "built ")
        yield group, driver


def test_invalid_parameters_at_runtime_are_refused_with_the_reason(running, tally):
    group, driver = running
    for node, cases in AT_RUNTIME.items():
        for name, (value, reason) in cases.items():
            (result,) = driver.set_parameters(node, {name: value})
            assert not result.successful, f"{node} accepted {name}={value!r}"
            assert reason in result.reason, f"{node} {name}: {result.reason}"
            tally.bad_input(f"parameter at runtime: {node} {name}")
    (result,) = driver.set_parameters("hdb_recogniser", {"window": "four"})  # a wrong type, refused by rclpy
    assert not result.successful and "type" in result.reason.lower(), result.reason
    tally.bad_input("parameter at runtime: hdb_recogniser wrong type")
    # Valid changes are taken: the recogniser reloads its model with the new window, and so on.
    for node, values in VALID.items():
        (result,) = driver.set_parameters(node, values)
        assert result.successful, f"{node}: {result.reason}"
    wait_for_log(group, "hdb_recogniser", "using model", count=2)
    # A method and its hyper-parameters, one change each: the model is reloaded with them.
    for values in ({"method": "hdb_track"}, {"method_options": ["blend_tasks=1"]}):
        (result,) = driver.set_parameters("hdb_recogniser", values)
        assert result.successful, result.reason
    wait_for_log(group, "hdb_recogniser", re.escape("(hdb_track, blend_tasks=1, period"))
    wait_for_log(group, "hdb_sim_robot", "publishing joint_states at 50.0 Hz")
    for name in ("hdb_recogniser", "hdb_synthesiser", "hdb_sim_robot", "hdb_builder"):
        assert group.alive(name), group.log(name)


def test_a_static_array_parameter_set_to_its_value_is_accepted_and_a_change_refused(domain, tally):
    """Over the parameter service a double array arrives as ``array.array('d', ...)``, which compared
    unequal to the list it was declared as: setting ``initial_positions`` unchanged was refused."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)  # nothing is spun
    robot = SimRobotNode(context=context, parameter_overrides=[Parameter("initial_positions", value=[0.5, -1.0])])
    try:
        for value in (array.array("d", [0.5, -1.0]), [0.5, -1.0]):
            (result,) = robot.set_parameters([Parameter("initial_positions", value=value)])
            assert result.successful, f"{value!r}: {result.reason}"
        (result,) = robot.set_parameters([Parameter("initial_positions", value=array.array("d", [0.5, 1.0]))])
        assert not result.successful and "initial_positions only take(s) effect at start" in result.reason
        tally.bad_input("parameter at runtime: hdb_sim_robot initial_positions changed as an array")
    finally:
        robot.destroy_node()
        rclpy.try_shutdown(context=context)


def test_window_updates_that_keep_failing_turn_diagnostics_to_warn_until_one_succeeds(gshape, tmp_path, tally):
    """An exhaustive search over 8 states runs at level 3 (4^8 sequences), but a cut_off keeping
    every node leaves all 8 of level 4 to search: 8^8 is more than max_sequences, every update fails."""
    failing = ["solver:=exhaustive", "window:=8", "cut_off:=1000.0", "diagnostics_period:=0.2"]
    arguments = [a for value in [f"model_path:={gshape.model}", *failing] for a in ("-p", value)]
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        group.start("hdb_recogniser", node_command("recogniser", "--ros-args", *arguments))
        wait_for_log(group, "hdb_recogniser", "ready: model")
        driver.wait_for_subscribers(driver.pose_pub)
        began = driver.now_ns()
        driver.stream(gshape.human[:100], gshape.period)

        def level(since: int) -> bytes | None:
            status = driver.status("hdb_recogniser", since)
            return None if status is None else status.level

        driver.wait_for(lambda: level(began) == DiagnosticStatus.WARN, 10, "a warning about the failing updates")
        status = driver.status("hdb_recogniser", began)
        failed = r"no answers: the last \d+ predictions failed: level 4 of \d+, 8 nodes considered: "
        assert re.search(failed + r"exhaustive search over 8\^8", status.message), status.message
        assert int(driver.status_values("hdb_recogniser", began)["prediction_failures_in_a_row"]) > 3
        assert not driver.count("/hdb/robot_path")
        (result,) = driver.set_parameters("hdb_recogniser", {"cut_off": 2.0})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", "using model", count=2)
        began = driver.now_ns()
        driver.stream(gshape.human[100:200], gshape.period)
        driver.wait_for(lambda: driver.count("/hdb/robot_path") > 0, 10, "answers")
        driver.wait_for(lambda: level(began) == DiagnosticStatus.OK, 10, "diagnostics back to OK")
    tally.bad_input("parameter: a search every update fails (told, WARN)")


def test_a_search_the_model_cannot_run_is_refused_at_start_and_at_runtime(gshape, tmp_path, tally):
    """Level 3 of the model, the first searched, has 4 nodes: an exhaustive search of 11 states
    would score 4^11 sequences in every window, more than max_sequences."""
    reason = "solver exhaustive with window 11 cannot run on this model: the first level searched, 3, has 4 nodes"
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        model = ["-p", f"model_path:={gshape.model}"]
        group.start(
            "p", node_command("recogniser", "--ros-args", *model, "-p", "solver:=exhaustive", "-p", "window:=11")
        )
        code = group.children["p"].wait(120)
        log = group.log("p", 40)
        assert code == 1 and reason in log and "Traceback" not in log, f"exit {code}\n{log}"
        tally.bad_input("parameter at start: an exhaustive search the model cannot run")
        group.start("hdb_recogniser", node_command("recogniser", "--ros-args", *model, "-p", "solver:=exhaustive"))
        wait_for_log(group, "hdb_recogniser", "ready: model")
        (result,) = driver.set_parameters("hdb_recogniser", {"window": 11})
        assert not result.successful and reason in result.reason, result.reason
        (result,) = driver.set_parameters("hdb_recogniser", {"window": 6})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", "using model", count=2)
        assert group.alive("hdb_recogniser")
        tally.bad_input("parameter at runtime: an exhaustive search the model cannot run")
