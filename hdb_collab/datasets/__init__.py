"""Demonstration data sets: LASA handwriting shapes paired into human-robot demonstrations."""

from hdb_collab.datasets.lasa import (
    COUPLED_PAIRS,
    DEFAULT_PAIRS,
    SHAPES,
    TIMINGS,
    LasaDemo,
    coupled_robot,
    load_pair,
    load_shape,
)

__all__ = [
    "COUPLED_PAIRS",
    "DEFAULT_PAIRS",
    "SHAPES",
    "TIMINGS",
    "LasaDemo",
    "coupled_robot",
    "load_pair",
    "load_shape",
]
