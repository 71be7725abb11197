"""``realtime_priority`` and ``cpu_dma_latency``: the live nodes' threads under SCHED_FIFO and the CPUs kept
awake while they run, or a warning and the system's settings."""

import os
import re
from pathlib import Path

import pytest

from hdb_collab.live.processes import ProcessError, ProcessGroup, node_command, ros_domain
from test.live.test_scheduling import current_cpu_latency, privileged
from test.nodes.conftest import wait_for_log


@pytest.mark.parametrize("module", ["recogniser", "synthesiser", "sim_robot"])
def test_a_live_node_runs_every_thread_at_the_priority_it_is_given(module, tmp_path):
    name = f"hdb_{module}"
    with ros_domain() as domain, ProcessGroup(domain, tmp_path) as group:
        child = group.start(name, node_command(module, "--ros-args", "-p", "realtime_priority:=1"))
        if not privileged():
            wait_for_log(
                group, name, r"realtime_priority 1 refused for \d+ of \d+ threads, which keep normal scheduling"
            )
            return
        wait_for_log(group, name, r"SCHED_FIFO priority 1 on all \d+ threads")
        threads = [int(tid) for tid in os.listdir(Path(f"/proc/{child.pid}/task"))]
        logged = int(re.search(r"on all (\d+) threads", group.log(name)).group(1))
        assert len(threads) >= logged > 3  # the DDS threads and the node's worker too
        assert all(os.sched_getscheduler(tid) == os.SCHED_FIFO for tid in threads)
        assert all(os.sched_getparam(tid).sched_priority == 1 for tid in threads)
        assert group.alive(name)


def test_the_cpu_request_ends_with_the_node(tmp_path):
    if not privileged():
        pytest.skip("holding /dev/cpu_dma_latency needs root")
    before = current_cpu_latency()
    with ros_domain() as domain, ProcessGroup(domain, tmp_path) as group:
        group.start("hdb_sim_robot", node_command("sim_robot", "--ros-args", "-p", "cpu_dma_latency:=2"))
        wait_for_log(group, "hdb_sim_robot", r"every CPU wakes within 2 us")
        assert current_cpu_latency() <= 2
    assert current_cpu_latency() == before


def test_a_priority_outside_the_range_stops_the_node_with_the_reason(tmp_path):
    with ros_domain() as domain, ProcessGroup(domain, tmp_path) as group:
        group.start("hdb_sim_robot", node_command("sim_robot", "--ros-args", "-p", "realtime_priority:=120"))
        with pytest.raises(ProcessError, match="exited with 1"):
            group.wait("hdb_sim_robot", timeout=60)
        assert "realtime_priority must be 0 (normal scheduling) or 1-99 (SCHED_FIFO), got 120" in group.log(
            "hdb_sim_robot"
        )
