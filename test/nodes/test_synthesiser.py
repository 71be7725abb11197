"""The synthesiser node in-process: every path accounted for at a stop, and one set of parameters a path.

The worker thread is stepped by hand where the interleaving matters, started where the race is real.
"""

import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hdb_collab.live.accounting import SYNTHESISER_COUNTS, synthesiser_counts
from hdb_collab.live.conversions import decode_joint_trajectory, encode_joint_trajectory
from hdb_collab.nodes.common import now_ns
from hdb_collab.nodes.synthesiser import SynthesiserNode
from test.conftest import ros_context

NAMES = ["joint_1", "joint_2"]


class Lines:
    """A logger that keeps every line it is given."""

    def __init__(self):
        self.lines = []

    def info(self, text, **_):
        self.lines.append(text)

    warning = error = info


class Recorded:
    """Stands in for a publisher: keeps what is published."""

    def __init__(self):
        self.messages = []

    def publish(self, message):
        self.messages.append(message)


def joint_state(node: SynthesiserNode) -> JointState:
    msg = JointState(name=NAMES, position=[0.0, 0.0], velocity=[0.0, 0.0])
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg


def path(node: SynthesiserNode, times=(0.0, 0.5, 1.0)) -> bytes:
    points = np.linspace([0.0, 0.0], [0.1, 0.04], len(times))
    return encode_joint_trajectory(now_ns(node), "", NAMES, np.array(times), points)


def closing_counts(node: SynthesiserNode, logger: Lines) -> dict[str, int]:
    """The counts of the closing line ``node`` logs as it is destroyed."""
    node.destroy_node()
    return synthesiser_counts("\n".join(logger.lines))


def accounted(counts: dict[str, int]) -> int:
    return sum(counts[name] for name in SYNTHESISER_COUNTS if name != "received")


def test_a_path_the_shutdown_catches_is_counted_unsent_in_the_slot_or_being_published():
    with ros_context() as context:
        node = SynthesiserNode(start_worker=False, context=context)
        logger = Lines()
        node.get_logger = lambda: logger
        node.on_joint_state(joint_state(node))
        node.on_path(path(node))
        assert node.worker.step() and node.published == 1
        rclpy.try_shutdown(context=context)  # Ctrl-C while the next path is being synthesised
        node.on_path(path(node))
        assert node.worker.step() and node.published == 1  # its publish refused
        node.on_path(path(node))  # and one more, left in the slot by the stopped worker
        counts = closing_counts(node, logger)
    assert accounted(counts) == counts["received"] == 3, counts
    assert counts["published"] == 1 and counts["unsent"] == 2, counts


@pytest.mark.parametrize("min_publish_period", [0.0, 0.02])
def test_every_path_received_while_paths_stream_into_a_stop_is_accounted_for(min_publish_period):
    """Stopped as ``spin`` stops it (the context shut down, then the node destroyed) with a path in
    the slot: the worker, waiting out ``min_publish_period``, took it after the stop or left it."""
    with ros_context() as context:
        node = SynthesiserNode(
            context=context, parameter_overrides=[Parameter("min_publish_period", value=min_publish_period)]
        )
        logger = Lines()
        node.get_logger = lambda: logger
        began = time.monotonic()
        while time.monotonic() - began < 0.5:
            node.on_joint_state(joint_state(node))
            node.on_path(path(node))
            time.sleep(0.003)
        rclpy.try_shutdown(context=context)
        counts = closing_counts(node, logger)
    assert counts["received"] > 50 and counts["published"] > 10, counts
    assert accounted(counts) == counts["received"], counts


@pytest.fixture(scope="module")
def context():
    with ros_context() as context:
        yield context


def test_a_path_is_planned_with_the_parameters_before_a_change_or_after_it_never_a_mix(context):
    """An atomic change to a shorter max_path_duration and a finer output_period lands while a path is
    being planned: mixed, the 2 s path passed the old 60 s bound and was planned at the new 0.01 s."""
    old = [Parameter("max_path_duration", value=60.0), Parameter("output_period", value=0.05)]
    new = [Parameter("max_path_duration", value=1.0), Parameter("output_period", value=0.01)]
    node = SynthesiserNode(start_worker=False, context=context, parameter_overrides=old)
    node.publisher = Recorded()
    current_joints = node.current_joints

    def changed_meanwhile(*args):
        assert node.set_parameters_atomically(new).successful
        return current_joints(*args)

    try:
        node.on_joint_state(joint_state(node))
        node.current_joints = changed_meanwhile
        node.on_path(path(node, (0.0, 1.0, 2.0)))
        assert node.worker.step()
        (sent,) = node.publisher.messages
        steps = np.diff(decode_joint_trajectory(sent).times)
        assert np.allclose(steps, 0.05), steps[:3]  # all old
        assert node.get_parameter("output_period").value == 0.01
        node.current_joints = current_joints
        node.on_joint_state(joint_state(node))
        node.on_path(path(node, (0.0, 1.0, 2.0)))
        assert node.worker.step()
        assert node.malformed == 1 and len(node.publisher.messages) == 1  # all new: 2 s > max_path_duration 1
    finally:
        node.destroy_node()
