"""The committed handover bags are the generator's data set, with a manifest of handover points."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from hdb_collab.bags import bag_folders, demonstrations_from_bags, read_messages, typestore
from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.datasets.handover import FAMILIES, generated
from hdb_collab.nodes.make_bags import MANIFEST, make_bags

HANDOVER = Path(__file__).parents[2] / "bags" / "handover"


@pytest.mark.parametrize("family", [f.name for f in FAMILIES])
def test_committed_bags_hold_the_generated_demonstrations(family):
    demos, _ = demonstrations_from_bags([HANDOVER / family], human_axes=("x", "y", "z"), sample_period=0.01)
    made = [d for d in generated() if d.family == family]
    manifest = json.loads((HANDOVER / family / MANIFEST).read_text())["demos"]
    assert [d.name for d in demos] == [m["bag"] for m in manifest]
    assert [m["name"] for m in manifest] == [d.demonstration.name for d in made]
    for got, want, entry in zip(demos, made, manifest, strict=True):
        assert got.joint_names == want.demonstration.joint_names
        np.testing.assert_allclose(got.human, want.demonstration.human, atol=1e-6)
        np.testing.assert_allclose(got.robot, want.demonstration.robot, atol=1e-9)
        np.testing.assert_allclose(entry["handover_point"], want.handover_point, rtol=0, atol=1e-15)
    # A demonstration's task is the folder holding its bag: the families are the model's tasks.
    assert {d.task for d in demos} == {family}


def test_a_model_of_several_families_holds_their_tasks(tmp_path):
    demos, _ = demonstrations_from_bags(
        [HANDOVER / "bin", HANDOVER / "shelf"], human_axes=("x", "y", "z"), sample_period=0.01
    )
    HierarchicalDatabase(DatabaseConfig(max_levels=3, kmeans_restarts=1)).fit(demos).save(tmp_path / "m.hdb")
    loaded = HierarchicalDatabase.load(tmp_path / "m.hdb")
    assert loaded.tasks == ("bin", "shelf")
    assert [d.task for d in loaded.demonstrations()] == ["bin"] * 24 + ["shelf"] * 24


def test_committed_bags_are_small_and_regenerate_to_the_rounding(tmp_path):
    """The generator remakes the committed bags: the same metadata and messages, stamps and
    strings exactly, floats to within rounding. Not byte for byte: numpy's and OpenBLAS's kernels
    are chosen by CPU, and on this machine (AMD EPYC, no AVX-512) 206 of the 336 messages of
    shelf/demo_00 differ from the committed ones in the last bit, which the compressed MCAP chunks
    carry on."""
    size = sum(p.stat().st_size for p in HANDOVER.rglob("*") if p.is_file())
    assert size < 5e6
    (folder,) = make_bags("handover:shelf", tmp_path)
    bags = bag_folders([folder])
    assert [bag.name for bag in bags] == [bag.name for bag in bag_folders([HANDOVER / "shelf"])]
    for bag in bags:
        committed = HANDOVER / "shelf" / bag.name
        assert (bag / "metadata.yaml").read_text() == (committed / "metadata.yaml").read_text()
        made, kept = read_messages(bag), read_messages(committed)
        assert [(m.topic, m.msgtype, m.timestamp) for m in made] == [(m.topic, m.msgtype, m.timestamp) for m in kept]
        for a, b in zip(made, kept, strict=True):
            _assert_same_message(
                typestore().deserialize_cdr(a.data, a.msgtype), typestore().deserialize_cdr(b.data, b.msgtype)
            )


def _assert_same_message(a: object, b: object, where: str = "") -> None:
    """Equal field by field, floats (and float arrays) to within rounding (1e-12 relative or absolute)."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _assert_same_message(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, float | np.ndarray) and np.asarray(a).dtype.kind == "f":
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=where)
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_message(x, y, f"{where}[{i}]")
    else:
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, where
