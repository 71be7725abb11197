"""Reliability suite: every test reports what it tried into one tally, printed at the end of the run.

``reliability: N bad inputs tried, M faults survived, L lost`` counts only what actually ran and was
checked: a bad input is counted once the test has seen it refused with the right message and the
node still up; a fault once the system was seen to recover; ``lost`` sums what a test measured as
lost (stored files damaged, window updates neither answered nor reported superseded).
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from hdb_collab.bags import bag_folders, read_demonstration
from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.live.processes import ProcessGroup, use_discovery_profile
from test.nodes.conftest import gshape_training

BAGS = Path(__file__).parents[2] / "bags"
# The test's own participants announce themselves as often as the nodes do (set at collection,
# before any test makes a ROS context: Fast DDS reads the profile once per process).
use_discovery_profile()


@dataclass
class Tally:
    bad_inputs: Counter = field(default_factory=Counter)
    faults: Counter = field(default_factory=Counter)
    losses: Counter = field(default_factory=Counter)
    figures: dict = field(default_factory=dict)
    used: bool = False

    def figure(self, name: str, value: object) -> None:
        """A measured figure (latency, memory, resume time), printed in the summary section."""
        self.figures[name] = value

    def bad_input(self, what: str, count: int = 1) -> None:
        """``count`` bad inputs of kind ``what`` were tried and handled as designed."""
        self.used = True
        self.bad_inputs[what] += count

    def fault(self, what: str) -> None:
        """A fault of kind ``what`` was injected and survived."""
        self.used = True
        self.faults[what] += 1

    def lost(self, what: str, count: int) -> None:
        """Record what a test measured as lost (0 is recorded too: it ran), then require nothing lost."""
        self.used = True
        self.losses[what] += int(count)
        assert count == 0, f"{count} lost: {what}"

    def summary(self) -> str:
        return (
            f"reliability: {sum(self.bad_inputs.values())} bad inputs tried, "
            f"{sum(self.faults.values())} faults survived, {sum(self.losses.values())} lost"
        )


TALLY = Tally()


@pytest.fixture(scope="session")
def tally() -> Tally:
    return TALLY


@dataclass(frozen=True)
class Pair:
    """A model of GShape:JShape built from 6 bags, and the 7th demonstration's human and robot."""

    model: Path
    db: HierarchicalDatabase
    human: np.ndarray  # (N, 2) human positions of the left-out demonstration, one every t_D
    robot: np.ndarray  # (N, 2) its robot joints
    period: float


@pytest.fixture(scope="session")
def gshape(tmp_path_factory) -> Pair:
    found = gshape_training()
    db = HierarchicalDatabase(DatabaseConfig()).fit(found.demonstrations, human_frame=found.frame_id)
    path = db.save(tmp_path_factory.mktemp("models") / "gshape.hdb")
    truth = read_demonstration(bag_folders([BAGS / "GShape_JShape"])[6])
    t = (truth.stamps - truth.stamps[0]) / 1e9
    grid = np.arange(0.0, t[-1], db.t_D)
    human = np.stack([np.interp(grid, t, c) for c in truth.human.T], axis=1)
    robot = np.stack([np.interp(grid, t, c) for c in truth.robot.T], axis=1)
    return Pair(path, db, human, robot, db.t_D)


def log_time(group: ProcessGroup, name: str, pattern: str, timeout: float = 60.0) -> int:
    """The time (ns, the node's own log stamp) of the first log line of ``name`` matching ``pattern``."""
    group.wait_for_log(name, pattern, timeout)
    for line in group.log_path(name).read_text(errors="replace").splitlines():
        if re.search(pattern, line) and (stamp := re.search(r"\[(\d+)\.(\d{9})\]", line)):
            return int(stamp.group(1)) * 1_000_000_000 + int(stamp.group(2))
    raise AssertionError(f"{name}: no time stamp on the line matching {pattern!r}")


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not TALLY.used:
        return
    terminalreporter.section("reliability")
    for title, counter in (("bad inputs", TALLY.bad_inputs), ("faults", TALLY.faults)):
        terminalreporter.write_line(f"{title}: " + ", ".join(f"{k} x{v}" for k, v in sorted(counter.items())))
    for name, value in TALLY.figures.items():
        terminalreporter.write_line(f"{name}: {value}")
    terminalreporter.write_line(TALLY.summary())
