"""Recogniser parameters that must fit the model: ``window`` (at most its longest demonstration) and
``start_level`` (deeper than the model: its deepest level, said once a model is swapped in)."""

import re

import numpy as np
import pytest
from rclpy.parameter import Parameter

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.nodes.recogniser import RecogniserNode
from test.conftest import ros_context, synthetic_demos
from test.nodes.test_bad_input import pose


@pytest.fixture(scope="module")
def context():
    with ros_context() as context:
        yield context


@pytest.fixture(scope="module")
def model(tmp_path_factory) -> tuple[str, HierarchicalDatabase]:
    database = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(synthetic_demos(3))
    return str(database.save(tmp_path_factory.mktemp("model") / "m.hdb")), database


def take_reload(node: RecogniserNode) -> None:
    """The reload a parameter change asked for, swapped in by a worker's round."""
    node.loading.result(timeout=30)
    node.worker.step()
    assert node.loading is None


def test_a_window_longer_than_the_models_longest_demonstration_is_refused_at_start_and_at_runtime(context, model):
    """``window:=100000`` was taken: 13 s an update on GShape:JShape, the first after ten minutes of
    poses, and the cost scale, calibrated on no window, silently 1."""
    path, database = model
    longest = int(np.diff(database.offsets).max())
    reason = f"window {longest + 1} is longer than the model's longest demonstration, {longest} states"
    too_long = Parameter("window", value=longest + 1)
    with pytest.raises(ValueError, match=f"^model_path {re.escape(path)}: {reason}"):  # spin: one fatal line, exit 1
        RecogniserNode(
            start_worker=False, context=context, parameter_overrides=[Parameter("model_path", value=path), too_long]
        )
    node = RecogniserNode(
        start_worker=False, context=context, parameter_overrides=[Parameter("model_path", value=path)]
    )
    try:
        (result,) = node.set_parameters([too_long])
        assert not result.successful and result.reason.startswith(reason), result.reason
        assert node.get_parameter("window").value == 4 and node.loading is None  # nothing reloaded
        assert node.set_parameters([Parameter("window", value=longest)])[0].successful
        take_reload(node)
        assert node.live.model.window == longest
    finally:
        node.destroy_node()


def test_a_start_level_deeper_than_the_model_is_said_once_each_time_a_model_is_swapped_in(context, model, capfd):
    path, database = model
    depth = database.depth
    said = (
        f"start_level {depth + 2} is deeper than model {path}, of {depth} levels: its search starts at level "
        f"{depth}, the deepest"
    )
    node = RecogniserNode(
        start_worker=False,
        context=context,
        parameter_overrides=[
            Parameter("model_path", value=path),
            Parameter("start_level", value=depth + 2),
            Parameter("max_cost", value=0.0),
        ],
    )
    try:
        for k in range(10):
            node.on_pose(pose(0.01 * k, 0.1 * k, 0.0))
            node.worker.step()
        assert node.counts["published"] > 0
        assert capfd.readouterr().err.count(said) == 1  # at the load, not at every update
        assert node.set_parameters([Parameter("window", value=5)])[0].successful  # a reload: a swap
        take_reload(node)
        assert capfd.readouterr().err.count(said) == 1
        assert node.set_parameters([Parameter("start_level", value=depth)])[0].successful
        take_reload(node)
        assert "is deeper than model" not in capfd.readouterr().err
    finally:
        node.destroy_node()
