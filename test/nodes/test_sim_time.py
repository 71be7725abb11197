"""The live nodes under ``use_sim_time:=true``, as when a bag is replayed with a ``/clock``."""

import signal

import pytest

from hdb_collab.live.processes import node_command
from test.nodes.conftest import wait_for_log
from test.reliability.driver import Driver

SIM_TIME = ("--ros-args", "-p", "use_sim_time:=true")


@pytest.mark.parametrize("module", ["recogniser", "synthesiser", "sim_robot"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_node_on_sim_time_with_no_clock_stops_on_a_signal(module, sig, group, domain):
    """No /clock yet (the bag not playing) or any more (it ended): sim time stands still."""
    child = group.start(module, node_command(module, *SIM_TIME))
    wait_for_log(group, module, "ready")
    with Driver(domain) as driver:
        assert driver.set_parameters(f"hdb_{module}", {}) == []  # answered: the node is spinning
    child.send_signal(sig)
    assert child.wait(10) == 0, group.log(module)
