"""A robot's nodes in a namespace of their own, as a cell of several robots runs them."""

from hdb_collab.bags import bag_folders, read_messages
from hdb_collab.live.accounting import recogniser_counts, synthesiser_counts, unaccounted
from hdb_collab.live.processes import node_command
from hdb_collab.nodes.probe import GraphProbe
from test.nodes.conftest import BAGS, REPO, wait_for_log
from test.reliability.driver import Driver

NAMESPACE = ("-r", "__ns:=/robot1")


def test_the_pipeline_runs_in_a_namespace_with_remapped_poses_and_says_whose_diagnostics(
    gshape_model, group, domain, tmp_path
):
    """``-r __ns:=/robot1`` on every node, the tracker's poses remapped in, the installed params file:
    poses, paths, joint states and trajectories connect under /robot1, and each node's status on the
    absolute /diagnostics names the namespace (it was ``hdb_recogniser`` for every robot's)."""
    bag = bag_folders([BAGS / "GShape_JShape"])[6]
    synthesiser_config = REPO / "config" / "hdb_synthesiser.yaml"
    group.start(
        "hdb_recogniser",
        node_command(
            "recogniser",
            "--ros-args",
            *NAMESPACE,
            "-r",
            "human/pose:=/tracker/pose",
            "-p",
            f"model_path:={gshape_model}",
        ),
    )
    group.start(
        "hdb_synthesiser",
        node_command("synthesiser", "--ros-args", *NAMESPACE, "--params-file", str(synthesiser_config)),
    )
    group.start("hdb_sim_robot", node_command("sim_robot", "--ros-args", *NAMESPACE))
    group.start("hdb_record", node_command("record", str(tmp_path / "run"), "--topics", "/robot1/joint_trajectory"))
    with GraphProbe(domain) as probe:
        for topic, count in (
            ("/tracker/pose", 1),
            ("/robot1/hdb/robot_path", 1),
            ("/robot1/hdb/model", 1),
            ("/robot1/joint_states", 2),
            ("/robot1/joint_trajectory", 2),
        ):
            probe.wait_for_subscribers(topic, count)
    with Driver(domain) as driver:
        replay = (
            "replay",
            str(bag),
            "--topics",
            "/human/pose",
            "--restamp",
            "--ros-args",
            "-r",
            "/human/pose:=/tracker/pose",
        )
        group.run("hdb_replay", node_command(*replay), timeout=120)
        named = ("robot1/hdb_recogniser", "robot1/hdb_synthesiser")
        driver.wait_for(lambda: all(driver.status(name) is not None for name in named), 10, f"statuses {named}")
        assert driver.status("hdb_recogniser") is None and driver.status("hdb_synthesiser") is None
    for name in ("hdb_record", "hdb_recogniser", "hdb_synthesiser", "hdb_sim_robot"):
        assert group.stop(name) == 0, group.log(name)
    recogniser = recogniser_counts(group.log_path("hdb_recogniser").read_text())
    synthesiser = synthesiser_counts(group.log_path("hdb_synthesiser").read_text())
    assert unaccounted(recogniser) == 0 and recogniser["updates"] > 1000 and recogniser["published"] > 100, recogniser
    assert synthesiser["no_start"] == synthesiser["too_old"] == synthesiser["rejected"] == 0, synthesiser
    trajectories = read_messages(tmp_path / "run", ["/robot1/joint_trajectory"])
    assert len(trajectories) == synthesiser["published"] > 100, synthesiser


def test_a_renamed_node_says_the_installed_params_file_sets_nothing_for_it(group):
    """ROS ignores a params file with no section for the node without a word: the node names it."""
    config = REPO / "config" / "hdb_synthesiser.yaml"
    command = node_command("synthesiser", "--ros-args", "--params-file", str(config), "-r", "__node:=left")
    group.start("left", command)
    wait_for_log(group, "left", "ready")
    wait_for_log(group, "left", rf"--params-file {config} sets nothing for /left: .* /\*\*/hdb_synthesiser only")
