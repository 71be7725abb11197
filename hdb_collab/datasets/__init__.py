"""Demonstration data sets: LASA shapes paired into human-robot demonstrations, and 3-D handovers."""

from hdb_collab.datasets.handover import SPECS as HANDOVER_SPECS
from hdb_collab.datasets.handover import load_handover
from hdb_collab.datasets.lasa import (
    COUPLED_PAIRS,
    DEFAULT_PAIRS,
    HELDOUT_PAIRS,
    PAIR_SETS,
    SHAPES,
    TIMINGS,
    LasaDemo,
    coupled_robot,
    load_shape,
)
from hdb_collab.datasets.specs import load_pair, load_tasks

__all__ = [
    "COUPLED_PAIRS",
    "DEFAULT_PAIRS",
    "HANDOVER_SPECS",
    "HELDOUT_PAIRS",
    "PAIR_SETS",
    "SHAPES",
    "TIMINGS",
    "LasaDemo",
    "coupled_robot",
    "load_handover",
    "load_pair",
    "load_shape",
    "load_tasks",
]
