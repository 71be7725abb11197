"""Real-time scheduling of a live process: every thread under ``SCHED_FIFO``.

On a loaded machine a node's answer waits in the kernel's run queue behind whatever else is
running: the latency tails of the live pipeline were scheduling, not computing (README,
Performance). A robot cell runs its control path at a real-time priority (ros2_control's loop is
``SCHED_FIFO``); the nodes can do the same. Linux keeps 5 % of each second for normal processes
(``/proc/sys/kernel/sched_rt_runtime_us``), so a busy real-time node cannot lock the machine up.
"""

from __future__ import annotations

import os
from pathlib import Path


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


def use_realtime_priority(priority: int) -> list[str]:
    """Put every thread of this process (the DDS threads too) under ``SCHED_FIFO`` at ``priority``.

    Threads started afterwards inherit the policy of the thread that starts them. 0 changes
    nothing. Returns the problems, one line per thread that could not be moved (no privilege:
    ``CAP_SYS_NICE`` or an ``rtprio`` limit is needed); those threads keep normal scheduling.
    """
    if check_priority(priority) == 0:
        return []
    problems = []
    for tid in threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except OSError as error:
            problems.append(f"thread {tid}: {error.strerror or error}")
    return problems
