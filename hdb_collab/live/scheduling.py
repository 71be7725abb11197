"""Real-time settings of a live process: every thread under ``SCHED_FIFO``; CPUs kept awake.

The latency of the live pipeline was mostly waiting, not computing (docs/PERFORMANCE.md): in the
kernel's run queue behind whatever else runs, and for a CPU to wake from idle at every message.
A robot cell runs its control path at a real-time priority (ros2_control's loop is
``SCHED_FIFO``) with the CPUs' wake-up latency bounded (a PM QoS request on
``/dev/cpu_dma_latency``, what tuned's latency-performance profile makes); the nodes can do both.
Linux keeps 5 % of each second for normal processes (``/proc/sys/kernel/sched_rt_runtime_us``),
so a busy real-time node cannot lock the machine up.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import NamedTuple

CPU_LATENCY = Path("/dev/cpu_dma_latency")


def check_priority(priority: int) -> int:
    """``priority`` if it is 0 (normal scheduling) or a ``SCHED_FIFO`` priority; else ``ValueError``."""
    low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if isinstance(priority, bool) or not isinstance(priority, int) or not (priority == 0 or low <= priority <= high):
        raise ValueError(
            f"realtime_priority must be 0 (normal scheduling) or {low}-{high} (SCHED_FIFO), got {priority!r}"
        )
    return priority


def threads() -> list[int]:
    """The ids of this process's threads."""
    return sorted(int(tid) for tid in os.listdir(Path("/proc/self/task")))


class PriorityOutcome(NamedTuple):
    """What ``use_realtime_priority`` did: the threads it found and a line per one it could not move."""

    threads: int
    problems: list[str]


def use_realtime_priority(priority: int) -> PriorityOutcome:
    """Put every thread of this process (the DDS threads too) under ``SCHED_FIFO`` at ``priority``.

    Threads started afterwards inherit the policy of the thread that starts them. 0 changes
    nothing. A thread that cannot be moved (no privilege: ``CAP_SYS_NICE`` or an ``rtprio`` limit
    is needed) keeps normal scheduling, and its problem is returned.
    """
    if check_priority(priority) == 0:
        return PriorityOutcome(0, [])
    found, problems = threads(), []
    for tid in found:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except OSError as error:
            problems.append(f"thread {tid}: {error.strerror or error}")
    return PriorityOutcome(len(found), problems)


def check_cpu_latency(microseconds: int) -> int:
    """``microseconds`` if it is -1 (the system's setting) or a wake-up latency bound; else ``ValueError``."""
    if isinstance(microseconds, bool) or not isinstance(microseconds, int) or microseconds < -1:
        raise ValueError(
            f"cpu_dma_latency must be -1 (the system's setting) or microseconds >= 0, got {microseconds!r}"
        )
    return microseconds


def hold_cpu_latency(microseconds: int, device: Path = CPU_LATENCY) -> int | None:
    """Ask the kernel to keep every CPU able to wake within ``microseconds`` (0: never idle deeper
    than polling), for as long as the returned descriptor stays open (the process's life, unless
    closed). -1 asks nothing (``None``). Raises ``OSError`` when the request cannot be made (it
    needs root: the device is the root's alone)."""
    if check_cpu_latency(microseconds) == -1:
        return None
    descriptor = os.open(device, os.O_WRONLY)
    try:
        os.write(descriptor, struct.pack("i", microseconds))
    except OSError:
        os.close(descriptor)
        raise
    return descriptor
