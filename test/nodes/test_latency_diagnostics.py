"""Both nodes say on /diagnostics where their share of the latency goes (callbacks called directly)."""

import numpy as np
from sensor_msgs.msg import JointState

from hdb_collab.nodes.synthesiser import SynthesiserNode
from test.conftest import ros_context
from test.nodes.test_bad_input import Recorded, answering_recogniser, pose


def stage_values(node, name):
    node.diagnostics_pub = Recorded()
    node.publish_diagnostics()
    (status,) = [s for s in node.diagnostics_pub.messages[-1].status if s.name == name]
    return {
        kv.key: float(kv.value)
        for kv in status.values
        if kv.key.split("_ms_")[0] in ("queue_wait", "compute", "in_node")
    }


def assert_consistent(values):
    assert set(values) == {
        f"{s}_ms_{f}" for s in ("queue_wait", "compute", "in_node") for f in ("median", "p99", "max")
    }
    assert all(v >= 0 for v in values.values())
    assert (
        values["queue_wait_ms_max"] <= values["in_node_ms_max"] and values["compute_ms_max"] <= values["in_node_ms_max"]
    )
    assert values["in_node_ms_median"] > 0


def test_the_recogniser_and_the_synthesiser_report_queue_wait_compute_and_time_in_node(tmp_path):
    with ros_context() as context:
        recogniser = answering_recogniser(context, tmp_path)
        synthesiser = SynthesiserNode(start_worker=False, context=context)
        try:
            assert stage_values(recogniser, "hdb_recogniser") == {}  # nothing answered yet
            paths = Recorded()
            recogniser.path_pub = paths
            start = recogniser.get_clock().now().nanoseconds / 1e9 - 1000.0  # pose(t) is stamped 1000 + t
            for k in range(10):  # stamped now: the synthesiser refuses paths older than max_path_age
                recogniser.on_pose(pose(start + 0.01 * k, 0.1 * k, 0.0))
                recogniser.worker.step()
            assert recogniser.counts["published"] > 0
            assert_consistent(stage_values(recogniser, "hdb_recogniser"))

            synthesiser.on_joint_state(JointState(name=["j1", "j2"], position=[0.0, 0.0]))
            synthesiser.publisher = Recorded()
            for path in paths.messages:
                synthesiser.on_path(path)
                assert synthesiser.worker.step()
            assert synthesiser.published == len(paths.messages)
            values = stage_values(synthesiser, "hdb_synthesiser")
            assert_consistent(values)
            np.testing.assert_allclose(
                values["in_node_ms_median"], values["queue_wait_ms_median"] + values["compute_ms_median"], rtol=0.5
            )
        finally:
            recogniser.destroy_node()
            synthesiser.destroy_node()
