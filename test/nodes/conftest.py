"""Node tests: real processes on a ROS domain of their own, discovery limited to this machine."""

from __future__ import annotations

import functools
import re
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hdb_collab.bags import DemonstrationSet, bag_folders, read_demonstration_bags
from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.live.processes import ProcessGroup

REPO = Path(__file__).parents[2]
BAGS = REPO / "bags"


def wait_for_log(group: ProcessGroup, name: str, pattern: str, timeout: float = 60.0, count: int = 1) -> None:
    """Wait until a child's log has ``count`` lines matching ``pattern`` (an event, not a fixed delay)."""
    group.wait_for_log(name, pattern, timeout, count)


def log_count(group: ProcessGroup, name: str, pattern: str) -> int:
    return len(re.findall(pattern, group.log_path(name).read_text(errors="replace")))


def until(condition: Callable[[], object], timeout: float = 30.0, interval: float = 0.02) -> bool:
    """Call ``condition`` every ``interval`` s until it holds (True) or ``timeout`` s have passed (False).

    The one deadline loop of the tests: a wait ends as soon as the effect is seen, so the timeout
    can be generous for a loaded machine at no cost when things work.
    """
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(interval)
    return True


def wait_for(
    condition: Callable[[], object], timeout: float = 30.0, what: str = "condition", interval: float = 0.02
) -> None:
    """``until``, failing the test (``AssertionError`` naming ``what``) if the condition never holds."""
    if not until(condition, timeout, interval):
        raise AssertionError(f"{what} not reached within {timeout} s")


def robot_means(db: HierarchicalDatabase) -> np.ndarray:
    """Every node's robot mean of every level, positions only ``(M, J)``: what a path of ``db`` is made of."""
    return np.concatenate([level.robot_mean[:, 0::2] for level in db.levels])


def source_of(points: np.ndarray, models: dict[str, np.ndarray]) -> str:
    """Which model (name -> its ``robot_means``) all points ``(T, J)`` of a path come from; 'mixed' if none."""
    for name, means in models.items():
        if np.all(np.min(np.linalg.norm(points[:, None, :] - means[None], axis=2), axis=1) < 1e-9):
            return name
    return "mixed"


@functools.cache
def gshape_training() -> DemonstrationSet:
    """The first six GShape:JShape bags, read once a session (the seventh is left out for testing)."""
    found = read_demonstration_bags(bag_folders([BAGS / "GShape_JShape"])[:6])
    assert not found.bad and len(found.demonstrations) == 6, found.report()
    return found


@pytest.fixture(scope="session")
def gshape_model(tmp_path_factory) -> Path:
    """GShape:JShape from its first six bags (a small tree: built in seconds); the seventh is left out."""
    path = tmp_path_factory.mktemp("model") / "gj.hdb"
    database = HierarchicalDatabase(DatabaseConfig(max_levels=4, kmeans_restarts=1))
    return database.fit(gshape_training().demonstrations).save(path)
