"""``colcon build`` installs the executables where ``ros2 run`` looks, and the installed recogniser works."""

import ast
import importlib.metadata
import os
import shutil
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree

from hdb_collab.bags import bag_folders, read_messages
from hdb_collab.live.accounting import recogniser_counts, unaccounted
from hdb_collab.live.processes import node_command
from test.nodes.conftest import BAGS, REPO, wait_for_log

EXECUTABLES = (
    "hdb_builder",
    "hdb_recogniser",
    "hdb_synthesiser",
    "hdb_replay",
    "hdb_record",
    "hdb_sim_robot",
    "hdb_make_bags",
)
NOT_SOURCES = (".venv", ".git", "build", "install", "log", "results", "test", "bench", "*.egg-info")


def test_colcon_build_installs_the_nodes_and_the_installed_recogniser_publishes(gshape_model, group, tmp_path):
    workspace = tmp_path / "ws"
    shutil.copytree(REPO, workspace / "src" / "hdb_collab", ignore=shutil.ignore_patterns(*NOT_SOURCES, "__pycache__"))
    colcon = Path(sys.executable).parent / "colcon"
    built = subprocess.run(
        [str(colcon), "build", "--base-paths", "src"],
        cwd=workspace,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"},
    )
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    lib = workspace / "install" / "hdb_collab" / "lib" / "hdb_collab"
    for name in EXECUTABLES:
        assert os.access(lib / name, os.X_OK), f"{name} not installed in {lib}"
    share = workspace / "install" / "hdb_collab" / "share" / "hdb_collab"
    assert (share / "config" / "hdb_recogniser.yaml").is_file()
    # The demonstrations, for an install without the sources (they were not installed).
    files = sorted(p.relative_to(REPO) for p in BAGS.rglob("*") if p.is_file())
    assert (
        len(files) > 100 and sorted(p.relative_to(share) for p in (share / "bags").rglob("*") if p.is_file()) == files
    )

    # The installed package, not this checkout, is what runs once the workspace is sourced.
    setup = workspace / "install" / "setup.sh"
    where = subprocess.run(
        ["sh", "-c", f'. "{setup}" && "{sys.executable}" -c "import hdb_collab; print(hdb_collab.__file__)"'],
        capture_output=True,
        text=True,
        check=True,
        cwd=workspace,  # not this checkout's folder, which python -c would put first on sys.path
    )
    assert where.stdout.strip().startswith(str(workspace / "install")), where.stdout

    left_out = bag_folders([BAGS / "GShape_JShape"])[6]  # the model is built from the first six
    recogniser = f'. "{setup}" && exec "{lib / "hdb_recogniser"}" --ros-args -p model_path:={gshape_model}'
    group.start("hdb_recogniser", ["sh", "-c", recogniser])
    group.start("hdb_record", node_command("record", str(tmp_path / "run"), "--topics", "/hdb/robot_path"))
    wait_for_log(group, "hdb_record", "recording /hdb/robot_path")
    group.run(
        "hdb_replay",
        node_command("replay", str(left_out), "--topics", "/human/pose", "--restamp", "--wait", "60"),
        timeout=120,
    )
    group.stop("hdb_record")
    assert group.stop("hdb_recogniser") == 0
    counts = recogniser_counts(group.log_path("hdb_recogniser").read_text())
    paths = read_messages(tmp_path / "run", ["/hdb/robot_path"])
    assert unaccounted(counts) == counts["withheld"] == counts["failed"] == 0 and counts["updates"] > 1000, counts
    assert len(paths) > 500  # what the recorder got of them once it had matched the recogniser


def ros_packages_imported() -> set[str]:
    """The ROS packages (those installed from ros-* distributions) the installed package imports."""
    distributions = importlib.metadata.packages_distributions()
    found = set()
    for source in (REPO / "hdb_collab").rglob("*.py"):
        for node in ast.walk(ast.parse(source.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            found.update(name.split(".")[0] for name in names)
    return {name for name in found if any(d.startswith("ros-") for d in distributions.get(name, ()))}


def test_package_xml_declares_every_ros_package_the_nodes_import():
    """rosdep installs what package.xml names: rcl_interfaces (every node's parameters) was missing."""
    declared = {e.text for e in ElementTree.parse(REPO / "package.xml").getroot().iter("exec_depend")}
    imported = ros_packages_imported()
    assert {"rclpy", "rcl_interfaces", "sensor_msgs"} <= imported  # the scan finds them
    assert imported - declared == set()
