"""Where the benchmarks put their figures: one JSON file each, in ``bench/results`` by default."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results"


def write_json(path: Path, document: dict) -> None:
    """``document`` as indented JSON at ``path``, its folder made if needed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=2) + "\n")


def timing_ms(seconds: np.ndarray | list[float]) -> dict[str, float]:
    """Median, 99th percentile and mean of wall times given in seconds, in ms, and their count."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "mean_ms": float(ms.mean()),
        "count": int(ms.size),
    }
