"""``guard_parameters``: a runtime change is applied as it was checked, and applying it never raises."""

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from hdb_collab.nodes.common import guard_parameters
from test.conftest import ros_context


@pytest.fixture(scope="module")
def context():
    with ros_context() as context:
        yield context


@pytest.fixture
def node(context):
    made = Node("hdb_guarded", context=context)
    made.declare_parameter("size", 1)
    yield made
    made.destroy_node()


def test_a_parameter_change_is_applied_as_checked_when_what_the_check_reads_changes_before_the_apply(node):
    """The change was checked again after it was set: a limit changed in between (the recogniser's
    model, swapped in by its worker) raised out of the parameter service into spin, ending the node."""
    limit, applied = [10], []

    def check(values):
        if values["size"] > limit[0]:
            raise ValueError(f"size {values['size']} exceeds {limit[0]}")
        return values["size"]

    guard_parameters(node, ["size"], check, lambda checked, changed: applied.append((checked, changed)))
    node.add_post_set_parameters_callback(lambda parameters: limit.__setitem__(0, 2))  # runs before the guard's
    assert node.set_parameters([Parameter("size", value=5)])[0].successful
    assert applied == [(5, {"size"})]
    assert not node.set_parameters([Parameter("size", value=3)])[0].successful  # the check as it is now
    assert applied == [(5, {"size"})] and node.get_parameter("size").value == 5


def test_a_parameter_change_that_cannot_be_applied_is_logged_and_the_node_keeps_running(node, capfd):
    def apply(checked, changed):
        raise RuntimeError("the loader is shut down")

    guard_parameters(node, ["size"], lambda values: values["size"], apply)
    assert node.set_parameters([Parameter("size", value=4)])[0].successful  # accepted, then not applied: no raise
    assert "parameter change ['size'] accepted but not applied: RuntimeError: the loader is shut down" in (
        capfd.readouterr().err
    )
