"""Benchmark of the core: building the GShape:JShape database and one recognition update.

An update is ``observe`` of one human state plus ``recognise`` (hierarchical search, future path
and timed robot path), window 4, streamed over a left-out demonstration. Writes
``bench/results/core.json``. Not a test: the figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, Recogniser, RecognitionConfig
from hdb_collab.datasets import load_pair


def time_updates(db: HierarchicalDatabase, states: np.ndarray, config: RecognitionConfig) -> np.ndarray:
    recogniser = Recogniser(db, config)
    for state in states[: config.window]:
        recogniser.observe(state)
    seconds = np.empty(states.shape[0] - config.window)
    for i, state in enumerate(states[config.window :]):
        start = time.perf_counter()
        recogniser.observe(state)
        recogniser.recognise()
        seconds[i] = time.perf_counter() - start
    return seconds


def summary(seconds: np.ndarray) -> dict[str, float]:
    return {
        "median_ms": float(np.median(seconds) * 1e3),
        "p99_ms": float(np.percentile(seconds, 99) * 1e3),
        "mean_ms": float(np.mean(seconds) * 1e3),
        "updates": int(seconds.size),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pair", default="GShape:JShape")
    parser.add_argument("--builds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "core.json")
    args = parser.parse_args(argv)

    demos = load_pair(args.pair)
    training, test = demos[:6], demos[6]
    build_seconds = []
    for _ in range(args.builds):
        start = time.perf_counter()
        db = HierarchicalDatabase(DatabaseConfig()).fit(training)
        build_seconds.append(time.perf_counter() - start)
    results = {
        "pair": args.pair,
        "timing": "recorded",
        "samples": db.n_samples,
        "levels": db.depth,
        "nodes_per_level": [level.size for level in db.levels],
        "build_seconds_median": float(np.median(build_seconds)),
        "build_seconds_all": build_seconds,
        "update": {},
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
    }
    for solver in ("dp", "exhaustive"):
        config = RecognitionConfig(window=4, solver=solver)
        results["update"][solver] = summary(time_updates(db, test.human, config))
    dp, ex = results["update"]["dp"], results["update"]["exhaustive"]
    results["exhaustive_over_dp_median"] = ex["median_ms"] / dp["median_ms"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
