"""One loader for every data set, by a pair-like spec: what the evaluation runner and hdb_make_bags take."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdb_collab.core.demonstrations import Demonstration, DemonstrationError, first_repeated
from hdb_collab.datasets import handover, lasa


def _is_handover(spec: str) -> bool:
    return isinstance(spec, str) and spec.startswith(handover.PREFIX)


def task_label(spec: str) -> str:
    """The spec as its demonstrations' task label has it (LASA names stripped); checks its form only."""
    return spec if _is_handover(spec) else lasa.pair_label(spec)


def load_pair(spec: str, timing: str = "recorded") -> list[Demonstration]:
    """LASA ``"H:R"`` or ``"H:R@coupled"``, or ``"handover:FAMILY"`` / ``"handover:all"``, in ``timing``."""
    if _is_handover(spec):
        return handover.load_spec(spec, timing)
    return lasa.load_pair(spec, timing)


def load_tasks(specs: Sequence[str], timing: str = "recorded") -> list[Demonstration]:
    """Several specs (each a task) at one period, for one database; handovers and LASA pairs do not mix."""
    kinds = {_is_handover(spec) for spec in specs}
    if len(kinds) > 1:
        raise DemonstrationError(
            f"specs {list(specs)}: handovers (3-D, six joints) and LASA pairs do not share a database"
        )
    demos = (
        [demo for spec in specs for demo in load_pair(spec, timing)]  # one tracker period already
        if kinds == {True}
        else lasa.load_tasks(specs, timing)
    )
    if (repeated := first_repeated(demo.name for demo in demos)) is not None:
        raise DemonstrationError(f"specs {list(specs)} hold demonstration {repeated!r} more than once")
    # Two tasks of one person's movement ("X:Y" and "X:Z", or a pair and its "@coupled" variant): the
    # task cannot be told from the person, and a left-out demonstration's twin stayed in training.
    seen: dict[bytes, str] = {}
    for demo in demos:
        movement = np.ascontiguousarray(demo.human_positions).tobytes()
        if (twin := seen.setdefault(movement, demo.name)) != demo.name:
            raise DemonstrationError(
                f"specs {list(specs)}: {twin} and {demo.name} have the same human movement; tasks in one "
                "database must differ in what the person does"
            )
    return demos
