"""Reliability suite: every test reports what it tried into one tally, printed at the end of the run.

``reliability: N bad inputs tried, M faults survived, L lost`` counts only what actually ran and was
checked: a bad input is counted once the test has seen it refused with the right message and the
node still up; a fault once the system was seen to recover; ``lost`` sums what a test measured as
lost (stored files damaged, window updates neither answered nor reported superseded).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import pytest

from hdb_collab.live.processes import ProcessGroup, ros_domain


@dataclass
class Tally:
    bad_inputs: Counter = field(default_factory=Counter)
    faults: Counter = field(default_factory=Counter)
    losses: Counter = field(default_factory=Counter)
    used: bool = False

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


@pytest.fixture
def domain():
    with ros_domain() as reserved:
        yield reserved


@pytest.fixture
def group(domain, tmp_path):
    with ProcessGroup(domain, tmp_path / "logs") as processes:
        yield processes


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not TALLY.used:
        return
    terminalreporter.section("reliability")
    for title, counter in (("bad inputs", TALLY.bad_inputs), ("faults", TALLY.faults)):
        terminalreporter.write_line(f"{title}: " + ", ".join(f"{k} x{v}" for k, v in sorted(counter.items())))
    terminalreporter.write_line(TALLY.summary())
