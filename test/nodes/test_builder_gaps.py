"""hdb_builder and a gap in a bag's poses or joint states: refused by default, read when max_stream_gap allows it."""

from __future__ import annotations

import re
from pathlib import Path

from hdb_collab.bags import bag_folders
from hdb_collab.core import HierarchicalDatabase
from hdb_collab.live.processes import ProcessGroup, node_command
from test.nodes.conftest import BAGS
from test.reliability.bad_bags import HUMAN, ROBOT, by_rewrite, copied, dropout

QUICK = ["-p", "max_levels:=5", "-p", "kmeans_restarts:=1", "-p", "announce_timeout:=0.5"]
GOOD = bag_folders([BAGS / "GShape_JShape"])


def build(group: ProcessGroup, name: str, bags: Path, output: Path, *parameters: str) -> str:
    """Run hdb_builder on ``bags`` (it must exit 0) and return its log."""
    arguments = ["-p", f"demonstrations:=[{bags}]", "-p", f"output:={output}", *parameters]
    group.run(name, node_command("builder", "--ros-args", *QUICK, *arguments), 180)
    return group.log_path(name).read_text(errors="replace")


def test_a_2_s_gap_in_the_poses_or_joint_states_is_refused_at_the_default_and_read_when_max_stream_gap_allows_it(
    group, tmp_path
):
    folder = tmp_path / "GShape_JShape"
    folder.mkdir()
    for good in GOOD[:2]:
        copied(good, folder / good.name)
    gapped = {  # the messages 2-4 s from the bag's start gone
        HUMAN: by_rewrite(dropout(HUMAN))(GOOD[2], folder / "pose_dropout"),
        ROBOT: by_rewrite(dropout(ROBOT))(GOOD[3], folder / "robot_dropout"),
    }
    log = build(group, "hdb_builder", folder, tmp_path / "default.hdb")
    for topic, bag in gapped.items():
        lines = [line for line in log.splitlines() if f"bad bag {bag}:" in line]
        assert len(lines) == 1, log
        assert re.search(
            rf"{topic} has a gap of 2\.0\d\d s between messages \d+ and \d+, 1\.9\d\d-4\.0\d\d s after the "
            r"bag's first stamp, longer than the bound of 0\.150 s "
            r"\(the floor of 0\.15 s; 10 x its median interval 0\.0059 s is less\)",
            lines[0],
        ), lines[0]
    assert "2 bad bag(s), 2 good: building from the 2 good bags only" in log, log
    assert sorted(HierarchicalDatabase.load(tmp_path / "default.hdb").demo_names) == [b.name for b in GOOD[:2]]
    # A bound longer than the gaps: both bags are read, their gaps bridged as the user allowed.
    log = build(group, "hdb_builder_allowing", folder, tmp_path / "allowed.hdb", "-p", "max_stream_gap:=2.5")
    assert "bad bag" not in log and "4 demonstrations" in log, log
    names = HierarchicalDatabase.load(tmp_path / "allowed.hdb").demo_names
    assert sorted(names) == sorted([b.name for b in GOOD[:2]] + ["pose_dropout", "robot_dropout"])
