"""``[]`` for a parameter that is no list: refused naming the parameter, the value and the type it takes.

rcl reads ``-p x:=[]`` as a parameter of no type: a list parameter takes it as its empty list
(``declare``), any other ended the node with rclpy's "The parameter 'x' is not initialized"; at
runtime rclpy refused it as "Wrong parameter type, expected 'Type.INTEGER' got 'Type.BYTE_ARRAY'".
"""

import re

import pytest
from rclpy.parameter import Parameter

from hdb_collab.live.processes import node_command
from hdb_collab.nodes.recogniser import RecogniserNode
from hdb_collab.nodes.synthesiser import SynthesiserNode
from test.conftest import ros_context


@pytest.fixture(scope="module")
def context():
    with ros_context() as context:
        yield context


def test_an_empty_list_for_a_parameter_that_is_no_list_ends_the_node_at_start_with_one_fatal_line(group):
    group.start("hdb_recogniser", node_command("recogniser", "--ros-args", "-p", "window:=[]"))
    code = group.children["hdb_recogniser"].wait(120)
    log = group.log("hdb_recogniser", 40)
    assert code == 1, log
    fatal = [line for line in log.splitlines() if "[FATAL]" in line]
    assert len(fatal) == 1 and fatal[0].endswith("window takes an integer (like 4), not a list: got []"), log
    assert "not initialized" not in log and "Traceback" not in log, log


@pytest.mark.parametrize(
    ("make", "name", "expected"),
    [
        (RecogniserNode, "cut_off", "cut_off takes a floating-point number (like 2.0), not a list: got []"),
        (RecogniserNode, "solver", "solver takes a string (like 'dp'), not a list: got []"),
        (
            SynthesiserNode,
            "use_joint_velocities",
            "use_joint_velocities takes a boolean (like True), not a list: got []",
        ),
    ],
)
def test_an_empty_list_at_start_for_a_float_a_string_or_a_boolean_is_refused_naming_its_type(
    context, make, name, expected
):
    with pytest.raises(ValueError, match=f"^{re.escape(expected)}$"):
        make(start_worker=False, context=context, parameter_overrides=[Parameter(name)])  # no type: []


def test_an_empty_list_at_runtime_for_a_parameter_that_is_no_list_is_refused_and_the_value_kept(context):
    """rclpy sends ``[]`` as a byte array, ``ros2 param set`` as a bool array."""
    node = RecogniserNode(start_worker=False, context=context)
    try:
        for kind in (Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY):
            for name, reason in (
                ("window", "window takes an integer (like 4), not a list: got []"),
                ("frame_id", "frame_id takes a string (like ''), not a list: got []"),
            ):
                (result,) = node.set_parameters([Parameter(name, kind, [])])
                assert not result.successful and result.reason == reason, f"{kind} {name}: {result.reason}"
        assert node.get_parameter("window").value == 4 and node.get_parameter("frame_id").value == ""
        (result,) = node.set_parameters([Parameter("robot_joint_names", Parameter.Type.BYTE_ARRAY, [])])
        assert result.successful and node.get_parameter("robot_joint_names").value == []  # a list's: its empty one
        assert node.set_parameters([Parameter("window", value=5)])[0].successful  # nothing left refusing
    finally:
        node.destroy_node()
