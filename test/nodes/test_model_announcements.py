"""hdb/model announcements reach the recogniser in any order and number: it ends on the newest.

The recogniser's worker is not started: each test takes loaded models in by hand (``settle``), at
the points where the worker could.
"""

import threading
from concurrent.futures import wait
from dataclasses import replace

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from std_msgs.msg import String

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.core.model_file import model_sha256
from hdb_collab.live.worker import process_batch
from hdb_collab.nodes import recogniser
from hdb_collab.nodes.recogniser import RecogniserNode
from test.conftest import ros_context, synthetic_demos
from test.nodes.test_bad_input import status_values


@pytest.fixture(scope="module")
def context():
    with ros_context() as context:
        yield context


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """Two small models of the same joints, A and B (different demonstrations)."""
    folder = tmp_path_factory.mktemp("models")
    quick = DatabaseConfig(min_node_size=10, max_levels=4)
    a = HierarchicalDatabase(quick).fit(synthetic_demos(3)).save(folder / "a.hdb")
    b = HierarchicalDatabase(quick).fit(synthetic_demos(4, seed=1)).save(folder / "b.hdb")
    return str(a), str(b)


@pytest.fixture
def node(context, models):
    """A recogniser using model A (worker not started)."""
    made = RecogniserNode(
        start_worker=False, context=context, parameter_overrides=[Parameter("model_path", value=models[0])]
    )
    assert made.model_in_use == models[0]
    yield made
    made.destroy_node()


def announce(node: RecogniserNode, path: str) -> None:
    """Announce ``path`` and wait until the loader thread has handled it (one thread, in order)."""
    node.on_model(String(data=path))
    node.loader.submit(lambda: None).result(timeout=30)


def settle(node: RecogniserNode) -> None:
    """Let the loader finish what is asked of it and take it in, as the worker would."""
    node.loader.submit(lambda: None).result(timeout=30)
    while node.loading is not None:
        wait([node.loading], timeout=30)
        node.take_loaded()


def test_an_announcement_of_the_model_in_use_after_another_one_is_the_newest_and_wins(node, models):
    """A rollback: B announced, then A again before B was swapped in. A was compared with the model in
    use (still A), dropped, and B swapped in for good (the topic is latched: A is never sent again)."""
    a, b = models
    announce(node, b)
    announce(node, a)
    assert node.loading is None  # B's load is dropped, and A is not loaded again: it is in use
    settle(node)
    assert node.model_in_use == a


def test_an_announcement_of_the_model_in_use_drops_a_load_that_is_done_but_not_taken(node, models):
    """B's load ended before A was announced, the worker had not swapped it in yet."""
    a, b = models
    announce(node, b)
    wait([node.loading], timeout=30)
    announce(node, a)
    settle(node)
    assert node.model_in_use == a and node.sha == model_sha256(a)


def test_an_announcement_after_a_swap_loads_the_model_announced(node, models):
    a, b = models
    announce(node, b)
    settle(node)
    assert node.model_in_use == b
    announce(node, a)
    assert node.loading is not None  # A is no longer in use: it is loaded again
    settle(node)
    assert node.model_in_use == a


def test_an_announcement_repeating_the_model_loading_loads_it_once(node, models):
    a, b = models
    announce(node, b)
    loading = node.loading
    announce(node, b)
    assert node.loading is loading  # the load of B under way is kept, not started again
    settle(node)
    assert node.model_in_use == b


def test_an_announcement_of_the_model_in_use_with_new_parameters_pending_reloads_it_with_them(node, models):
    """A rollback to A while B reloads with window 5: A as in use (window 4) is not what the node moves to."""
    a, b = models
    announce(node, b)
    assert node.set_parameters([Parameter("window", value=5)])[0].successful  # reloads B, window 5
    announce(node, a)
    settle(node)
    assert node.model_in_use == a and node.live.model.window == 5


def test_a_burst_of_announcements_costs_one_hash_of_the_newest(node, models, monkeypatch):
    """2000 announcements of the model in use queued 2000 hashes on the loader; one announced after
    them came into use only after all were hashed. Only the newest one waiting matters."""
    a, b = models
    hashed = []

    def counted(path):
        hashed.append(path)
        return model_sha256(path)

    monkeypatch.setattr(recogniser, "model_sha256", counted)
    busy, release = threading.Event(), threading.Event()

    def running():  # the loader thread busy with a load or a hash, as the burst comes
        busy.set()
        release.wait(30)

    node.loader.submit(running)
    try:
        assert busy.wait(30)
        for _ in range(2000):
            node.on_model(String(data=a))
        node.on_model(String(data=b))
        assert node.loader._work_queue.qsize() <= 1  # the loader's queue (concurrent.futures): bounded
    finally:
        release.set()
    settle(node)
    assert hashed == [b] and node.model_in_use == b


def test_a_parameter_change_checked_before_a_model_swap_is_applied_after_it_without_ending_the_node(context, tmp_path):
    """The change was checked when set and checked again after, against the model the worker had swapped
    in meanwhile; the second check raised out of the parameter service into spin: exit 1."""
    quick = DatabaseConfig(min_node_size=200, max_levels=4)
    HierarchicalDatabase(quick).fit(synthetic_demos(3)).save(tmp_path / "small.hdb")
    big = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(synthetic_demos(3))
    big.save(tmp_path / "big.hdb")
    node = RecogniserNode(
        start_worker=False,
        context=context,
        parameter_overrides=[
            Parameter("model_path", value=str(tmp_path / "small.hdb")),
            Parameter("solver", value="exhaustive"),
            Parameter("start_level", value=4),
        ],
    )
    try:
        assert max(level.size for level in HierarchicalDatabase.load(tmp_path / "small.hdb").levels) < 8
        swapped = []

        def worker_swaps_now(parameters):  # rclpy runs the newest post-set callback first: before the guard's
            announce(node, str(tmp_path / "big.hdb"))
            settle(node)  # the worker's take_loaded, between the change's check and its apply
            swapped.append(node.model_in_use)

        node.add_post_set_parameters_callback(worker_swaps_now)
        # 8 nodes on big's level 4: 8^8 sequences, more than max_sequences; small's 4^8 are fine.
        assert node.set_parameters([Parameter("window", value=8)])[0].successful
        assert swapped == [str(tmp_path / "big.hdb")] and node.config.window == 8
        node.remove_post_set_parameters_callback(worker_swaps_now)
        settle(node)  # the reload with window 8 cannot run on big: refused, big kept, said
        assert node.model_in_use == str(tmp_path / "big.hdb") and "cannot run on this model" in node.last_refusal
    finally:
        node.destroy_node()


def test_poses_queued_before_a_swap_to_a_model_of_other_axes_are_refused_and_counted(node):
    """A pose is read as the axes of the model in use when it arrives; the worker may swap in a model
    that reads others (x, z) before it takes the pose."""
    pose = PoseStamped()
    pose.header.stamp.sec, pose.header.frame_id = 1000, node.expected_frame()
    node.on_pose(pose)
    queued = node.inbox.take_all(0.0)
    assert [sample.axes for sample in queued] == [node.live.model.human_axes]
    node.live.swap(replace(node.live.model, human_axes=("x", "z")))
    node.on_batch(process_batch(node.live, queued, lambda: None))
    assert node.rejected == {"other axes": 1}


def test_poses_queued_before_a_swap_to_a_model_of_another_frame_are_refused_and_counted(context, tmp_path):
    """A pose is checked against the frame expected when it arrives (the model's); the worker may swap
    in a model of another frame, same axes, before it takes the pose: it went into the new window."""
    quick = DatabaseConfig(min_node_size=10, max_levels=4)
    world = HierarchicalDatabase(quick).fit(synthetic_demos(3), human_frame="world").save(tmp_path / "world.hdb")
    camera = HierarchicalDatabase(quick).fit(synthetic_demos(3), human_frame="camera").save(tmp_path / "camera.hdb")
    node = RecogniserNode(
        start_worker=False,
        context=context,
        parameter_overrides=[Parameter("model_path", value=str(world)), Parameter("max_cost", value=0.0)],
    )

    def pose(k: int, frame: str) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1000, 10_000_000 * k, frame
        msg.pose.position.x = 0.1 * k
        return msg

    try:
        for k in range(6):  # enough for window updates, had they been taken
            node.on_pose(pose(k, "world"))
        announce(node, str(camera))
        wait([node.loading], timeout=30)
        node.worker.step()  # the camera model swapped in first, then the poses queued for the world one
        assert node.model_in_use == str(camera) and node.expected_frame() == "camera"
        assert node.rejected == {"other frame": 6} and node.live.updates == 0
        for k in range(6, 12):
            node.on_pose(pose(k, "camera"))
            node.worker.step()
        assert node.rejected == {"other frame": 6} and node.counts["published"] > 0
        assert status_values(node)["poses_rejected_other_frame"] == "6"
    finally:
        node.destroy_node()
