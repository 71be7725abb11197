"""Node tests: real processes on a ROS domain of their own, discovery limited to this machine."""

from __future__ import annotations

import re
from pathlib import Path

from hdb_collab.live.processes import ProcessGroup

REPO = Path(__file__).parents[2]
BAGS = REPO / "bags"


def wait_for_log(group: ProcessGroup, name: str, pattern: str, timeout: float = 60.0, count: int = 1) -> None:
    """Wait until a child's log has ``count`` lines matching ``pattern`` (an event, not a fixed delay)."""
    group.wait_for_log(name, pattern, timeout, count)


def log_count(group: ProcessGroup, name: str, pattern: str) -> int:
    return len(re.findall(pattern, group.log_path(name).read_text(errors="replace")))


def recogniser_counts(log: str) -> dict[str, int]:
    """The recogniser's closing line: updates = published + superseded + withheld + failed + unsent (nothing lost)."""
    found = re.search(
        r"(\d+) window updates, (\d+) paths published, (\d+) superseded \(newest wins\), "
        r"(\d+) withheld \(low confidence\), (\d+) failed, (\d+) unsent \(shutting down\)",
        log,
    )
    assert found, log[-2000:]
    names = ("updates", "published", "superseded", "withheld", "failed", "unsent")
    return dict(zip(names, map(int, found.groups()), strict=True))


def unaccounted(counts: dict[str, int]) -> int:
    """Window updates neither answered, superseded, withheld, failed nor caught by the shutdown: lost."""
    return counts["updates"] - sum(counts[k] for k in ("published", "superseded", "withheld", "failed", "unsent"))


def synthesiser_counts(log: str) -> dict[str, int]:
    """The synthesiser's closing line."""
    found = re.search(
        r"(\d+) trajectories published, (\d+) rejected, (\d+) superseded \(newest wins\), "
        r"(\d+) without a known start",
        log,
    )
    assert found, log[-2000:]
    return dict(zip(("published", "rejected", "superseded", "no_start"), map(int, found.groups()), strict=True))
