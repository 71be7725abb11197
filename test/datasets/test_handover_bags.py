"""The committed handover bags are the generator's data set, with a manifest of handover points."""

import json
from pathlib import Path

import numpy as np
import pytest

from hdb_collab.bags import bag_folders, demonstrations_from_bags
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


def test_committed_bags_are_small_and_regenerate_identically(tmp_path):
    size = sum(p.stat().st_size for p in HANDOVER.rglob("*") if p.is_file())
    assert size < 5e6
    (folder,) = make_bags("handover:shelf", tmp_path)
    for bag in bag_folders([folder]):
        (mcap,) = bag.glob("*.mcap")
        assert mcap.read_bytes() == (HANDOVER / "shelf" / bag.name / mcap.name).read_bytes()
