"""One loader for every data set, by a pair-like spec: what the evaluation runner and hdb_make_bags take."""

from __future__ import annotations

from hdb_collab.core.demonstrations import Demonstration
from hdb_collab.datasets import handover, lasa


def load_pair(spec: str, timing: str = "recorded") -> list[Demonstration]:
    """LASA ``"H:R"`` or ``"H:R@coupled"``, or ``"handover:FAMILY"`` / ``"handover:all"``, in ``timing``."""
    if isinstance(spec, str) and spec.startswith(handover.PREFIX):
        return handover.load_spec(spec, timing)
    return lasa.load_pair(spec, timing)
