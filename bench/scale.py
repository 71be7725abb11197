"""Benchmark of scale: how build time, memory and one recognition update grow with the database.

Two kinds of database, both with the default ``DatabaseConfig`` and window 4:

- ``lasa30``: all 30 LASA shapes in one database (each shape paired with itself, one task each,
  ``load_tasks`` at one common period: 210 demonstrations).
- ``synthetic``: random-walk demonstrations of 7 human and 7 robot dimensions (positions; the
  states add central-difference velocities: 14 dimensions each), 1000 states each, from 10 000 up
  to 1 000 000 states in all.

Each database is built in a fresh process (``--one``), so its peak resident set
(``resource.getrusage``) is its own; ``tracemalloc`` is not used (it slows numpy's allocations and
misses scikit-learn's). An update is ``observe`` + ``recognise`` (search, path, robot path) of one
state of a demonstration left out of the build. Writes ``bench/results/scale.json`` and the
log-log plot ``bench/results/scaling.png``. Not a test: the figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from output import RESULTS, machine, write_json

from hdb_collab.core import DatabaseConfig, Demonstration, HierarchicalDatabase, Recogniser, RecognitionConfig

SIZES = (10_000, 30_000, 100_000, 300_000, 1_000_000)
DEMO_LENGTH = 1000


def random_walks(count: int, seed: int) -> list[Demonstration]:
    """``count`` demonstrations of ``DEMO_LENGTH`` states: smoothed 7-D random walks, human and robot."""
    rng = np.random.default_rng(seed)
    axes, joints = tuple(f"x{i}" for i in range(7)), tuple(f"joint_{i}" for i in range(7))
    demos = []
    for d in range(count):
        human, robot = (np.cumsum(rng.normal(scale=0.01, size=(DEMO_LENGTH, 7)), axis=0) for _ in range(2))
        demos.append(Demonstration.from_positions(f"walk{d}", human, robot, 0.01, axes, joints))
    return demos


def lasa30() -> tuple[list[Demonstration], list[Demonstration]]:
    """All 30 shapes' 7 demos each for the build; the same demos streamed (one a shape) for updates."""
    from hdb_collab.datasets import load_tasks
    from hdb_collab.datasets.lasa import SHAPES

    demos = load_tasks([f"{shape}:{shape}" for shape in SHAPES])
    return demos, demos[6::7]


def update_seconds(db: HierarchicalDatabase, streams: list[Demonstration], limit: int) -> np.ndarray:
    """Seconds of ``observe`` + ``recognise`` for up to ``limit`` states of ``streams``."""
    recogniser, seconds = Recogniser(db, RecognitionConfig(window=4)), []
    per_stream = max(limit // len(streams), 8)
    for demo in streams:
        recogniser.reset()
        for state in demo.human[:per_stream]:
            start = time.perf_counter()
            recogniser.observe(state)
            recogniser.recognise()
            seconds.append(time.perf_counter() - start)
    return np.array(seconds)


def measure_one(kind: str, states: int) -> dict:
    """Build one database in this process and time updates; the peak RSS is this process's."""
    if kind == "lasa30":
        demos, streams = lasa30()
    else:
        demos = random_walks(states // DEMO_LENGTH, seed=0)
        streams = random_walks(4, seed=1)  # left out: random walks the database has not seen
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    db = HierarchicalDatabase(DatabaseConfig()).fit(demos)
    build = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    seconds = update_seconds(db, streams, limit=2000)
    return {
        "kind": kind,
        "states": db.n_samples,
        "demonstrations": db.n_demos,
        "human_dimensions": int(db.human.shape[1]),
        "levels": db.depth,
        "nodes_per_level": [level.size for level in db.levels],
        "build_seconds": build,
        "peak_rss_mib": peak,
        "peak_rss_before_build_mib": rss_before,
        "update_median_ms": float(np.median(seconds) * 1e3),
        "update_p99_ms": float(np.percentile(seconds, 99) * 1e3),
        "updates": int(seconds.size),
    }


def plot(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hdb_collab.evaluation.figures import save_figure

    synthetic = [r for r in runs if r["kind"] == "synthetic"]
    lasa = [r for r in runs if r["kind"] == "lasa30"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in (
        (axes[0], "build_seconds", "build time (s)"),
        (axes[1], "update_median_ms", "update median (ms)"),
    ):
        ax.loglog([r["states"] for r in synthetic], [r[key] for r in synthetic], "o-", label="random walks, 7-D")
        ax.loglog([r["states"] for r in lasa], [r[key] for r in lasa], "s", label="30 LASA shapes")
        ax.set_xlabel("states in the database")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    axes[1].set_ylim(0.05, 5.0)  # a constant update looks constant, not like noise magnified
    if synthetic:
        n = np.array([r["states"] for r in synthetic], dtype=float)
        axes[0].loglog(n, synthetic[0]["build_seconds"] * n / n[0], ":", color="gray", label="linear")
        axes[0].legend()
    fig.suptitle("HDB build and one recognition update (window 4, DP) against database size")
    save_figure(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--one", nargs=2, metavar=("KIND", "STATES"), help="measure one database, print JSON")
    parser.add_argument("--out", type=Path, default=RESULTS / "scale.json")
    parser.add_argument("--plot", type=Path, default=RESULTS / "scaling.png")
    parser.add_argument("--replot", action="store_true", help="only redraw the plot from --out")
    args = parser.parse_args(argv)
    if args.replot:
        plot(json.loads(args.out.read_text())["runs"], args.plot)
        return 0
    if args.one:
        print(json.dumps(measure_one(args.one[0], int(args.one[1]))))
        return 0
    runs = []
    for kind, states in [("lasa30", 0)] + [("synthetic", n) for n in args.sizes]:
        output = subprocess.run(
            [sys.executable, __file__, "--one", kind, str(states)], check=True, capture_output=True, text=True
        ).stdout
        runs.append(json.loads(output.strip().splitlines()[-1]))
        r = runs[-1]
        print(
            f"{kind:9s} {r['states']:>9d} states: build {r['build_seconds']:7.2f} s, "
            f"peak RSS {r['peak_rss_mib']:6.0f} MiB, "
            f"update median {r['update_median_ms']:.3f} ms, p99 {r['update_p99_ms']:.3f} ms"
        )
    results = {"machine": machine(), "runs": runs}
    write_json(args.out, results)
    plot(runs, args.plot)
    print(f"wrote {args.out} and {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
