"""The model loader fuzzed: byte flips and truncations of a valid file raise ModelFileError or load the same model."""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, ModelFileError
from test.conftest import synthetic_demos

BUILT = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(
    synthetic_demos(3), human_frame="world"
)
FOLDER = Path(tempfile.mkdtemp(prefix="hdb_fuzz_"))
ORIGINAL = BUILT.save(FOLDER / "model.hdb").read_bytes()
with zipfile.ZipFile(FOLDER / "model.hdb") as _archive:
    # Zip structures (local headers, the central directory at the end) are where a flip is not
    # caught by a member's CRC-32: aim a share of the flips at them.
    STRUCTURE = [info.header_offset + k for info in _archive.infolist() for k in range(30 + len(info.filename))]
STRUCTURE += list(range(len(ORIGINAL) - 22 - 46 * 40, len(ORIGINAL)))
STRUCTURE = [p for p in STRUCTURE if 0 <= p < len(ORIGINAL)]


def same_model(a: HierarchicalDatabase, b: HierarchicalDatabase) -> bool:
    if (a.t_D, a.human_axes, a.joint_names, a.demo_names, a.demo_tasks, a.human_frame, a.config, a.depth) != (
        b.t_D,
        b.human_axes,
        b.joint_names,
        b.demo_names,
        b.demo_tasks,
        b.human_frame,
        b.config,
        b.depth,
    ):
        return False
    arrays = [(a.human, b.human), (a.robot, b.robot), (a.offsets, b.offsets), (a.scaler.scale, b.scaler.scale)]
    arrays += [(x.labels, y.labels) for x, y in zip(a.levels, b.levels, strict=True)]
    arrays += [(x.parent, y.parent) for x, y in zip(a.levels, b.levels, strict=True)]
    return all(np.array_equal(x, y) for x, y in arrays)


def load_bytes(data: bytes) -> HierarchicalDatabase:
    handle, name = tempfile.mkstemp(dir=FOLDER, suffix=".hdb")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(data)
        return HierarchicalDatabase.load(name)
    finally:
        os.unlink(name)


flips = st.lists(
    st.tuples(
        st.one_of(st.integers(0, len(ORIGINAL) - 1), st.sampled_from(STRUCTURE)),
        st.integers(1, 255),
    ),
    min_size=1,
    max_size=8,
)


def check(data: bytes, outcomes: dict[str, int]) -> None:
    """Loading ``data`` raises ModelFileError (and nothing else), or gives exactly the saved model."""
    try:
        loaded = load_bytes(data)
    except ModelFileError:
        outcomes["refused"] += 1
        return
    assert same_model(loaded, BUILT), "a damaged file loaded as a different model"
    outcomes["same model"] += 1


def test_byte_flips_never_load_a_wrong_model(tally):
    outcomes = {"refused": 0, "same model": 0}

    @settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
    @given(flips)
    def flipped(changes):
        data = bytearray(ORIGINAL)
        for position, mask in changes:
            data[position] ^= mask
        check(bytes(data), outcomes)

    flipped()
    assert outcomes["refused"] > 0, outcomes
    tally.bad_input("model file: random byte flips", sum(outcomes.values()))


def test_truncations_are_refused(tally):
    outcomes = {"refused": 0, "same model": 0}

    @settings(max_examples=150, deadline=None, database=None)
    @given(st.integers(0, len(ORIGINAL) - 1))
    def truncated(length):
        with pytest.raises(ModelFileError):
            load_bytes(ORIGINAL[:length])
        outcomes["refused"] += 1

    truncated()
    tally.bad_input("model file: random truncations", sum(outcomes.values()))


def test_inserted_bytes_never_load_a_wrong_model(tally):
    outcomes = {"refused": 0, "same model": 0}

    @settings(max_examples=100, deadline=None, database=None)
    @given(st.integers(0, len(ORIGINAL) - 1), st.binary(min_size=1, max_size=64))
    def inserted(position, junk):
        check(ORIGINAL[:position] + junk + ORIGINAL[position:], outcomes)

    inserted()
    tally.bad_input("model file: random insertions", sum(outcomes.values()))
    assert load_bytes(ORIGINAL) is not None
