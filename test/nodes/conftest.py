"""Node tests: real processes on a ROS domain of their own, discovery limited to this machine."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hdb_collab.bags import bag_folders, demonstrations_from_bags
from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.live.processes import ProcessGroup

REPO = Path(__file__).parents[2]
BAGS = REPO / "bags"


def wait_for_log(group: ProcessGroup, name: str, pattern: str, timeout: float = 60.0, count: int = 1) -> None:
    """Wait until a child's log has ``count`` lines matching ``pattern`` (an event, not a fixed delay)."""
    group.wait_for_log(name, pattern, timeout, count)


def log_count(group: ProcessGroup, name: str, pattern: str) -> int:
    return len(re.findall(pattern, group.log_path(name).read_text(errors="replace")))


@pytest.fixture(scope="session")
def gshape_model(tmp_path_factory) -> Path:
    """GShape:JShape from its first six bags (a small tree: built in seconds); the seventh is left out."""
    demos, _ = demonstrations_from_bags(bag_folders([BAGS / "GShape_JShape"])[:6])
    path = tmp_path_factory.mktemp("model") / "gj.hdb"
    return HierarchicalDatabase(DatabaseConfig(max_levels=4, kmeans_restarts=1)).fit(demos).save(path)
