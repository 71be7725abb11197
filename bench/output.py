"""Where the benchmarks put their figures: one JSON file each, in ``bench/results`` by default."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np

from hdb_collab.core import strict_json
from hdb_collab.core.atomic import write_text_atomically

RESULTS = Path(__file__).parent / "results"


def write_json(path: Path, document: dict) -> None:
    """``document`` as indented strict JSON at ``path``, its folder made if needed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(path, strict_json.dumps(document, indent=2))


def machine() -> dict[str, object]:
    """What the figures were measured on: the same code moves 1.5-3 x between two of our hosts
    (numpy's AVX-512 kernels on one, not on the other), so every result file says which it was."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    cpuinfo = Path("/proc/cpuinfo")
    models = [
        line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")
    ]
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": models[0] if models else platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "numpy": np.__version__,
        "numpy_simd": [name for name in __cpu_dispatch__ if __cpu_features__.get(name)],
        "load_before": os.getloadavg(),
    }


def timing_ms(seconds: np.ndarray | list[float]) -> dict[str, float]:
    """Median, 99th percentile and mean of wall times given in seconds, in ms, and their count."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_ms": float(ms.mean()),
        "count": int(ms.size),
    }
