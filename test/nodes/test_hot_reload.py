"""The recogniser switches to a newly announced model while poses stream, losing no update."""

from hdb_collab.bags import bag_folders
from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.live.accounting import recogniser_counts, unaccounted
from hdb_collab.live.processes import node_command
from hdb_collab.live.recorded_run import RecordedRun
from test.nodes.conftest import BAGS, gshape_training, log_count, robot_means, source_of, wait_for_log

QUICK = ["-p", "max_levels:=5", "-p", "kmeans_restarts:=1"]


def test_a_new_model_is_swapped_in_between_updates(group, tmp_path):
    gshape = bag_folders([BAGS / "GShape_JShape"])
    quick = DatabaseConfig(max_levels=5, kmeans_restarts=1)  # as QUICK builds model B
    HierarchicalDatabase(quick).fit(gshape_training().demonstrations).save(tmp_path / "a.hdb")
    # Model B is of another pair: the poses are far from its demonstrations, so no confidence check.
    recogniser = node_command(
        "recogniser", "--ros-args", "-p", f"model_path:={tmp_path / 'a.hdb'}", "-p", "max_cost:=0.0"
    )
    group.start("hdb_recogniser", recogniser)
    group.start(
        "hdb_record", node_command("record", str(tmp_path / "run"), "--topics", "/human/pose", "/hdb/robot_path")
    )
    wait_for_log(group, "hdb_recogniser", "using model .*a.hdb")
    group.start(
        "hdb_replay",
        node_command("replay", str(gshape[6]), "--topics", "/human/pose", "--restamp", "--loop", "--subscribers", "2"),
    )
    wait_for_log(group, "hdb_record", "recording /hdb/robot_path")
    # A whole round of the bag is answered by A before B is built (a quick build could otherwise
    # land before A's first recorded answer on a busy machine).
    wait_for_log(group, "hdb_replay", "played", timeout=60)
    # Model B (another pair, another period) is built and announced while the poses stream.
    training = str(BAGS / "Trapezoid_Worm")
    group.run(
        "hdb_builder",
        node_command(
            "builder",
            "--ros-args",
            "-p",
            f"demonstrations:=[{training}]",
            "-p",
            f"output:={tmp_path / 'b.hdb'}",
            *QUICK,
        ),
        timeout=120,
    )
    wait_for_log(group, "hdb_recogniser", "using model .*b.hdb")
    played = log_count(group, "hdb_replay", "played")
    wait_for_log(group, "hdb_replay", "played", timeout=30, count=played + 1)  # once round after the switch
    group.stop("hdb_replay")
    group.stop("hdb_record")
    assert group.alive("hdb_recogniser")
    assert group.stop("hdb_recogniser") == 0
    counts = recogniser_counts(group.log_path("hdb_recogniser").read_text())
    published = counts["published"]
    assert unaccounted(counts) == counts["withheld"] == counts["failed"] == 0, counts

    a, b = HierarchicalDatabase.load(tmp_path / "a.hdb"), HierarchicalDatabase.load(tmp_path / "b.hdb")
    run = RecordedRun.read(tmp_path / "run", ("x", "y"), ("joint_1", "joint_2"))
    assert len(run.path_stamps) == published
    models = {"a": robot_means(a), "b": robot_means(b)}
    source = [source_of(points, models) for points in _robot_paths(tmp_path / "run")]
    switch = source.index("b")
    assert set(source[:switch]) == {"a"} and set(source[switch:]) == {"b"}, "one switch, from A to B"
    assert switch > 50 and len(source) - switch > 50
    # The pose right after the last answer of A was answered by B: no update lost at the switch
    # (unless the recogniser fell behind there, and answered the newest pose only).
    index = {stamp: i for i, stamp in enumerate(run.pose_stamps.tolist())}
    step = index[int(run.path_stamps[switch])] - index[int(run.path_stamps[switch - 1])]
    assert step == 1 or (counts["superseded"] > 0 and step > 1)


def _robot_paths(bag):
    from hdb_collab.bags import read_messages
    from hdb_collab.live.conversions import joint_trajectory_arrays

    return [joint_trajectory_arrays(m.decode())[2] for m in read_messages(bag, ["/hdb/robot_path"])]
