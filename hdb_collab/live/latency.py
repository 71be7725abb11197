"""Where a node's share of the latency goes: recent durations of each stage, for ``/diagnostics``.

A live answer waits in a queue for the worker thread (``queue_wait``), is computed (``compute``)
and sent; ``in_node`` is the whole time from the input's arrival to the output's publish. What is
not in a node is transport and the other nodes. Nothing here imports ROS.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterable

import numpy as np

STAGES = ("queue_wait", "compute", "in_node")
RECENT = 1000  # answers summarised (about 6 s at the GShape:JShape database period)


class StageTimes:
    """The last ``capacity`` durations (seconds) of each stage; added from any thread."""

    def __init__(self, stages: Iterable[str] = STAGES, capacity: int = RECENT) -> None:
        self._times = {stage: deque(maxlen=capacity) for stage in stages}
        self._lock = threading.Lock()

    def add(self, **seconds: float) -> None:
        """One answer's durations, by stage name (``add(queue_wait=..., compute=...)``)."""
        with self._lock:
            for stage, value in seconds.items():
                self._times[stage].append(value)

    def summary(self) -> dict[str, str]:
        """``<stage>_ms_median``, ``_p99`` and ``_max`` over the recent answers (empty before any)."""
        with self._lock:
            recent = {stage: np.array(values) for stage, values in self._times.items() if values}
        out = {}
        for stage, values in recent.items():
            ms = values * 1e3
            out[f"{stage}_ms_median"] = f"{np.median(ms):.3f}"
            out[f"{stage}_ms_p99"] = f"{np.percentile(ms, 99):.3f}"
            out[f"{stage}_ms_max"] = f"{ms.max():.3f}"
        return out
