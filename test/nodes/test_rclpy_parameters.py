"""``[]`` for a parameter rclpy declares itself (``use_sim_time``) is refused as for the nodes' own:
naming the type it takes (``common._not_a_list``).

rclpy declares ``use_sim_time`` (and ``start_type_description_service``) as it makes the node, before
the node's first line: given ``-p use_sim_time:=[]`` (a parameter of no type) that ended every node
with rclpy's "The parameter 'use_sim_time' is not initialized: use_sim_time". At runtime the nodes'
refusal of ``[]`` already covered it (the pre-set callback ``declare`` adds sees every parameter).
"""

from hdb_collab.live.processes import node_command
from test.nodes.conftest import BAGS, wait_for_log
from test.reliability.driver import Driver

BAG = BAGS / "GShape_JShape" / "demo_0"
NODES = {"hdb_recogniser": "recogniser", "hdb_synthesiser": "synthesiser", "hdb_sim_robot": "sim_robot"}


def test_an_empty_list_for_a_parameter_rclpy_declares_ends_the_node_at_start_with_one_fatal_line(group, tmp_path):
    refusal = "use_sim_time takes a boolean (like False), not a list: got []"
    sim_time = ("--ros-args", "-p", "use_sim_time:=[]")
    started = {  # name: (command, the fatal line's end)
        **{name: (node_command(module, *sim_time), refusal) for name, module in NODES.items()},
        "type descriptions": (
            node_command("recogniser", "--ros-args", "-p", "start_type_description_service:=[]"),
            "start_type_description_service takes a boolean (like True), not a list: got []",
        ),
        "hdb_builder": (node_command("builder", *sim_time), "invalid parameter: " + refusal),
        # the tools: hdb_replay made its node outside spin and gave rclpy's traceback
        "hdb_replay": (node_command("replay", str(BAG), "--subscribers", "0", *sim_time), refusal),
        "hdb_record": (node_command("record", str(tmp_path / "out"), "--topics", "/clock", *sim_time), refusal),
    }
    for name, (command, _) in started.items():
        group.start(name, command)
    expected = {name: end for name, (_, end) in started.items()}
    for name in started:
        code = group.children[name].wait(120)
        log = group.log(name, 40)
        assert code == 1, f"{name}: exit {code}\n{log}"
        fatal = [line for line in log.splitlines() if "[FATAL]" in line]
        assert len(fatal) == 1 and fatal[0].endswith(expected[name]), f"{name}:\n{log}"
        assert "not initialized" not in log and "Traceback" not in log, f"{name}:\n{log}"


def test_an_empty_list_for_use_sim_time_at_runtime_is_refused_naming_its_type_and_true_taken(group, domain):
    """Not a defect before: checked so that it stays so (rclpy's own refusal was "Wrong parameter type,
    expected 'Type.BOOL' got 'Type.BYTE_ARRAY'")."""
    for name, module in NODES.items():
        group.start(name, node_command(module))
    with Driver(domain) as driver:
        for name in NODES:
            wait_for_log(group, name, "ready")
            (result,) = driver.set_parameters(name, {"use_sim_time": []})  # sent as a byte array
            assert not result.successful, name
            assert result.reason == "use_sim_time takes a boolean (like False), not a list: got []", result.reason
            (result,) = driver.set_parameters(name, {"use_sim_time": True})
            assert result.successful, f"{name}: {result.reason}"
            assert group.alive(name), group.log(name)
