"""Real-time settings: every thread under SCHED_FIFO (those started later too) and the CPUs kept awake, or a
clear refusal."""

import json
import os
import struct
import subprocess
import sys

import pytest

from hdb_collab.live import scheduling
from hdb_collab.live.scheduling import (
    CPU_LATENCY,
    check_cpu_latency,
    check_priority,
    hold_cpu_latency,
    use_realtime_priority,
)

# Runs in a child process: a real-time pytest would outrank everything else on the machine.
CHILD = """
import json, os, threading
from hdb_collab.live.scheduling import threads, use_realtime_priority
stop = threading.Event()
before = threading.Thread(target=stop.wait); before.start()
found, problems = use_realtime_priority(1)
after = threading.Thread(target=stop.wait); after.start()
policies = {tid: os.sched_getscheduler(tid) for tid in threads()}
stop.set(); before.join(); after.join()
fifo = sum(policy == os.SCHED_FIFO for policy in policies.values())
print(json.dumps({"problems": problems, "fifo": fifo, "threads": len(policies), "found": found}))
"""


def privileged() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def test_every_thread_runs_fifo_and_threads_started_later_inherit_it():
    result = json.loads(
        subprocess.run([sys.executable, "-c", CHILD], capture_output=True, check=True, text=True).stdout
    )
    assert result["threads"] >= 3  # main, one started before and one after (and numpy's BLAS threads)
    assert result["found"] == result["threads"] - 1  # all but the one started after the call
    if privileged():
        assert result["problems"] == [] and result["fifo"] == result["threads"]
    else:  # an unprivileged user: each thread there at the call refused, by name, and left as it was
        assert result["fifo"] == 0 and len(result["problems"]) == result["threads"] - 1
        assert all("not permitted" in problem for problem in result["problems"])


def test_a_refusal_is_reported_per_thread_and_nothing_raises(monkeypatch):
    def refuse(tid, policy, parameters):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(scheduling.os, "sched_setscheduler", refuse)
    found, problems = use_realtime_priority(5)
    assert len(problems) == found == len(scheduling.threads()) >= 1
    assert all(problem.startswith("thread ") and problem.endswith("Operation not permitted") for problem in problems)


def test_zero_leaves_the_scheduling_alone(monkeypatch):
    monkeypatch.setattr(scheduling.os, "sched_setscheduler", lambda *a: pytest.fail("scheduling changed"))
    assert use_realtime_priority(0) == (0, [])
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.mark.parametrize("priority", [-1, 100, 1.5, True, "5"])
def test_a_priority_outside_fifo_s_range_is_refused_with_the_range(priority):
    with pytest.raises(ValueError, match=r"0 \(normal scheduling\) or 1-99"):
        check_priority(priority)


def current_cpu_latency() -> int:
    descriptor = os.open(CPU_LATENCY, os.O_RDONLY)
    try:
        return struct.unpack("i", os.read(descriptor, 4))[0]
    finally:
        os.close(descriptor)


def test_the_cpu_wake_up_request_is_written_and_lasts_while_it_is_held(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    held = hold_cpu_latency(7, device)
    os.close(held)
    assert struct.unpack("i", device.read_bytes()) == (7,)  # the kernel's format: one native int
    if not os.access(CPU_LATENCY, os.W_OK):
        with pytest.raises(OSError):
            hold_cpu_latency(7)
        return
    before = current_cpu_latency()
    held = hold_cpu_latency(7)
    try:
        assert current_cpu_latency() == min(before, 7)  # the kernel keeps the strictest request
    finally:
        os.close(held)
    assert current_cpu_latency() == before  # released with its descriptor


def test_minus_one_asks_the_kernel_nothing(tmp_path):
    assert hold_cpu_latency(-1, tmp_path / "absent") is None


@pytest.mark.parametrize("microseconds", [-2, 1.5, True, "0"])
def test_a_cpu_latency_that_is_no_bound_is_refused(microseconds):
    with pytest.raises(ValueError, match=r"-1 \(the system's setting\) or microseconds >= 0"):
        check_cpu_latency(microseconds)
