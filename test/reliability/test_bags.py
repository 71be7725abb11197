"""Bad demonstration bags, real files, a real hdb_builder process: every bad bag reported, nothing lost."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hdb_collab.bags import bag_folders, demonstrations_from_bags, read_demonstration
from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.core.model_file import file_sha256, read_header
from hdb_collab.live.processes import ProcessError, node_command
from test.nodes.conftest import BAGS
from test.reliability.bad_bags import BAD_BAGS, REORDERED, copied

QUICK = ["-p", "max_levels:=5", "-p", "kmeans_restarts:=1", "-p", "announce_timeout:=0.5"]
GOOD = bag_folders([BAGS / "GShape_JShape"])


def files_of(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with its SHA-256: what is stored, to show nothing was changed."""
    return {str(p): file_sha256(p) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def bag_set(tmp_path_factory):
    """A folder of 5 good bags, one with its joints in another order, and one bag of every bad kind."""
    root = tmp_path_factory.mktemp("bag_set") / "bags"
    root.mkdir()
    for bag in GOOD[:5]:
        copied(bag, root / bag.name)
    REORDERED(GOOD[5], root / "reordered_joints")
    bad = {}
    for k, (kind, (make, pattern)) in enumerate(BAD_BAGS.items()):
        path = make(GOOD[k % len(GOOD)], root / f"bad_{k:02d}")
        bad[kind] = (path, pattern)
    return root, bad


def builder(*parameters: str) -> list[str]:
    return node_command("builder", "--ros-args", *QUICK, *parameters)


def log_of(group, name: str) -> str:
    return group.log_path(name).read_text(errors="replace")


def test_the_builder_reports_every_bad_bag_and_builds_from_the_good_ones(bag_set, group, tmp_path, tally):
    root, bad = bag_set
    missing = root.parent / "no_such_bag"
    stored = files_of(root)
    out = tmp_path / "model.hdb"
    group.run("hdb_builder", builder("-p", f"demonstrations:=[{root}, {missing}]", "-p", f"output:={out}"), 180)
    log = log_of(group, "hdb_builder")
    for kind, (path, pattern) in bad.items():
        lines = [line for line in log.splitlines() if f"bad bag {path}:" in line]
        assert len(lines) == 1, f"{kind}: {path} not reported once\n{log}"
        assert re.search(pattern, lines[0]), f"{kind}: {lines[0]}"
        tally.bad_input(f"bag: {kind}")
    assert re.search(rf"bad bag {missing}: .*does not exist", log)
    tally.bad_input("bag: missing folder")
    assert f"{len(bad) + 1} bad bag(s), 6 good: building from the 6 good bags only" in log
    db = HierarchicalDatabase.load(out)
    assert sorted(db.demo_names) == sorted([b.name for b in GOOD[:5]] + ["reordered_joints"])
    assert db.human_frame == "world" and db.joint_names == ("joint_1", "joint_2")
    # The bag with its joints in the other order was read by name: its robot is the original's.
    reordered = db.demonstrations()[db.demo_names.index("reordered_joints")]
    original = read_demonstration(GOOD[5])
    assert abs(reordered.robot_positions[0] - original.robot[0]).max() < 1e-9
    tally.bad_input("bag: robot joints in another order (read by name)")
    tally.lost("bag files changed by a build", sum(files_of(root)[p] != sha for p, sha in stored.items()))


def previous_model(tmp_path: Path) -> tuple[Path, bytes]:
    """A model built from two good bags, to show a failed build leaves it as it was."""
    out = tmp_path / "model.hdb"
    demos, sources = demonstrations_from_bags(GOOD[:2])
    db = HierarchicalDatabase(DatabaseConfig(max_levels=4, kmeans_restarts=1)).fit(demos, sources=sources)
    db.save(out)
    return out, out.read_bytes()


def test_strict_refuses_to_build_and_the_previous_model_is_kept(bag_set, group, tmp_path, tally):
    root, bad = bag_set
    out, before = previous_model(tmp_path)
    with pytest.raises(ProcessError, match="exited with 1"):
        group.run(
            "hdb_builder", builder("-p", f"demonstrations:=[{root}]", "-p", f"output:={out}", "-p", "strict:=true"), 180
        )
    log = log_of(group, "hdb_builder")
    assert f"{len(bad)} bad bag(s), 6 good; strict is set, so no model is built: the previous model is left" in log
    assert all(f"bad bag {path}:" in log for path, _ in bad.values()), log
    tally.bad_input("builder: strict with bad bags")
    tally.lost("previous model after a refused strict build", int(out.read_bytes() != before))
    HierarchicalDatabase.load(out)


def test_fewer_than_two_good_bags_build_nothing_and_the_previous_model_is_kept(bag_set, group, tmp_path, tally):
    root, bad = bag_set
    out, before = previous_model(tmp_path)
    few = tmp_path / "few"
    few.mkdir()
    copied(GOOD[0], few / "good")
    for kind in ("truncated MCAP", "no robot topic", "stamps repeated"):
        copied(bad[kind][0], few / bad[kind][0].name)
    with pytest.raises(ProcessError, match="exited with 1"):
        group.run("hdb_builder", builder("-p", f"demonstrations:=[{few}]", "-p", f"output:={out}"), 180)
    log = log_of(group, "hdb_builder")
    assert "3 bad bag(s), 1 good, at least 2 are needed: the previous model is left as it was" in log, log
    tally.bad_input("builder: a single good bag left")
    tally.lost("previous model after a failed build", int(out.read_bytes() != before))
    assert read_header(out)["demo_names"] == [b.name for b in GOOD[:2]]


def test_a_single_good_bag_and_no_bad_one_builds_nothing_either(group, tmp_path, tally):
    """MIN_GOOD_BAGS held only when some bag was bad: one good bag alone was built into a model of
    one demonstration, which the recogniser's ip_mixture refuses."""
    out, before = previous_model(tmp_path)
    one = copied(GOOD[0], tmp_path / "one" / GOOD[0].name)
    for name, given in (("hdb_builder", one), ("hdb_builder_folder", one.parent)):  # the bag, or its folder
        with pytest.raises(ProcessError, match="exited with 1"):
            group.run(name, builder("-p", f"demonstrations:=[{given}]", "-p", f"output:={out}"), 180)
        log = log_of(group, name)
        assert re.search(
            rf"only 1 demonstration bag in \['{given}'\], at least 2 are needed: the previous model is left as it was",
            log,
        ), log
        assert "bad bag" not in log, log
    tally.bad_input("builder: a single bag, none bad")
    tally.lost("previous model after a one-bag build", int(out.read_bytes() != before))


def test_max_uncovered_share_sets_how_much_of_a_bag_the_robot_may_miss(bag_set, group, tmp_path, tally):
    """The bag whose joint states start 30 % late is refused at the default 0.1 and read at 0.5,
    its poses before the robot's first joint state left out and logged."""
    root, bad = bag_set
    few = tmp_path / "few"
    few.mkdir()
    for good in GOOD[:2]:
        copied(good, few / good.name)
    late = bad["robot covers too little"][0]
    copied(late, few / late.name)
    out = tmp_path / "model.hdb"
    arguments = ("-p", f"demonstrations:=[{few}]", "-p", f"output:={out}", "-p", "max_uncovered_share:=0.5")
    group.run("hdb_builder", builder(*arguments), 180)
    log = log_of(group, "hdb_builder")
    assert "bad bag" not in log, log
    assert re.search(rf"bag {few / late.name}: \d+ pose\(s\) before the robot's first joint state and 0 after", log)
    assert sorted(HierarchicalDatabase.load(out).demo_names) == sorted([b.name for b in GOOD[:2]] + [late.name])
    tally.bad_input("bag: robot covers too little, allowed by max_uncovered_share")
