"""Demonstration data sets: LASA handwriting shapes paired into human-robot demonstrations."""

from hdb_collab.datasets.lasa import DEFAULT_PAIRS, SHAPES, TIMINGS, LasaDemo, load_pair, load_shape, load_tasks

__all__ = ["DEFAULT_PAIRS", "SHAPES", "TIMINGS", "LasaDemo", "load_pair", "load_shape", "load_tasks"]
