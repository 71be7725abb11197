"""Benchmark of deep trees: a DP on the transitions seen (``solve_dp_sparse``) against the dense block.

A tree split down to single samples (GShape:JShape, six demonstrations built, ``min_node_size`` 2,
``variability_threshold`` 0, ``max_levels`` 10 / 14 / 20: deepest level 512 / 4918 / 6999 nodes)
and the seventh demonstration streamed, window 4, searched from level 3 (``hierarchical``) and
from the deepest level (``flat``: every node considered). Each configuration runs in a fresh process
(``--one``), with the DP above ``SPARSE_DP_NODES`` on the transitions seen (``sparse``) or always
on the dense ``(K, K)`` block (``dense``, the search before), so its peak resident set is its own;
each update's recognised sequences are hashed, and the two solvers' hashes must agree. Also the
solvers alone on sets of a deep level's neighbouring nodes (``crossover``), their costs looked up as
the search does, which ``SPARSE_DP_NODES`` comes from. Writes ``bench/results/deep_tree.json``.
Not a test: the figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import resource
import subprocess
import sys
import time
import timeit
from pathlib import Path

import numpy as np
from output import RESULTS, machine, write_json

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, Recogniser, RecognitionConfig, recognition
from hdb_collab.datasets import load_pair

MAX_LEVELS = (10, 14, 20)
UPDATES = 40  # states streamed: the dense flat search takes about a second each at 6999 nodes


def deep_tree(max_levels: int) -> tuple[HierarchicalDatabase, np.ndarray]:
    """The tree of six GShape:JShape demonstrations split down to single samples, and the seventh's states."""
    demos = load_pair("GShape:JShape")
    config = DatabaseConfig(min_node_size=2, variability_threshold=0.0, max_levels=max_levels)
    return HierarchicalDatabase(config).fit(demos[:6]), demos[6].human


def one(max_levels: int, search: str, solver: str) -> dict[str, object]:
    """Update times, peak memory and the answers' hash of one configuration, in this process."""
    if solver == "dense":
        recognition.SPARSE_DP_NODES = sys.maxsize
    db, states = deep_tree(max_levels)
    start_level = db.depth if search == "flat" else 3
    recogniser = Recogniser(db, RecognitionConfig(window=4, start_level=start_level))
    digest, seconds = hashlib.sha256(), []
    for state in states[:UPDATES]:
        begin = time.perf_counter()
        recogniser.observe(state)
        result = recogniser.recognise()
        seconds.append(time.perf_counter() - begin)
        for step in result.steps:
            digest.update(step.sequence.tobytes() + step.kept.tobytes() + np.float64(step.cost).tobytes())
        digest.update(result.robot_path.points.tobytes())
    return {
        "deepest_nodes": db.levels[-1].size,
        "update_median_ms": float(np.median(seconds[4:]) * 1e3),  # once the window is full
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "answers_sha256": digest.hexdigest(),
    }


def crossover(max_levels: int = 12) -> list[dict[str, object]]:
    """Seconds of each solver, the costs among the nodes looked up as the search does, on runs of
    neighbouring nodes of the deepest level (the children of kept nodes are such runs)."""
    db, _ = deep_tree(max_levels)
    level = db.levels[-1]
    costs = recognition.TransitionCosts.of(level.transitions, 1.0)
    rng = np.random.default_rng(0)
    rows = []
    for count in (16, 32, 48, 64, 96, 128, 256, 512):
        for window in (4, 16):
            start = int(rng.integers(0, level.size - count + 1))
            nodes = np.arange(start, start + count)
            distances = rng.random((window, count))

            solvers = {
                "dense": lambda d=distances, v=nodes: recognition.solve_dp_arrays(d, costs.among(v), 2.0),
                "sparse": lambda d=distances, v=nodes: recognition.solve_dp_sparse(d, costs.sparse_among(v), 2.0),
            }
            a, b = (solve() for solve in solvers.values())
            assert a.cost == b.cost and np.array_equal(a.sequence, b.sequence) and np.array_equal(a.kept, b.kept)
            ms = {name: min(timeit.repeat(solve, number=50, repeat=5)) / 50 * 1e3 for name, solve in solvers.items()}
            rows.append({"nodes": count, "window": window, "dense_ms": ms["dense"], "sparse_ms": ms["sparse"]})
            print(f"{count:4d} nodes, window {window:2d}: dense {ms['dense']:.3f} ms, sparse {ms['sparse']:.3f} ms")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--one", nargs=3, metavar=("MAX_LEVELS", "SEARCH", "SOLVER"), help="one configuration: JSON")
    parser.add_argument("--out", type=Path, default=RESULTS / "deep_tree.json")
    args = parser.parse_args(argv)
    if args.one:
        max_levels, search, solver = args.one
        print(json.dumps(one(int(max_levels), search, solver)))
        return 0
    document = {"machine": machine(), "updates": UPDATES, "sparse_dp_nodes": recognition.SPARSE_DP_NODES, "runs": []}
    for max_levels in MAX_LEVELS:
        for search in ("hierarchical", "flat"):
            measured = {}
            for solver in ("sparse", "dense"):
                done = subprocess.run(
                    [sys.executable, __file__, "--one", str(max_levels), search, solver],
                    check=True,
                    capture_output=True,
                    text=True,
                )
                measured[solver] = json.loads(done.stdout.splitlines()[-1])
            same = measured["sparse"]["answers_sha256"] == measured["dense"]["answers_sha256"]
            row = {"max_levels": max_levels, "search": search, **measured, "identical": same}
            row["speedup"] = measured["dense"]["update_median_ms"] / measured["sparse"]["update_median_ms"]
            document["runs"].append(row)
            dense, sparse = measured["dense"], measured["sparse"]
            print(
                f"max_levels {max_levels} ({sparse['deepest_nodes']} nodes), {search}: "
                f"update {dense['update_median_ms']:.3f} -> {sparse['update_median_ms']:.3f} ms, "
                f"peak {dense['peak_rss_mb']:.0f} -> {sparse['peak_rss_mb']:.0f} MB, identical {same}"
            )
    document["crossover"] = crossover()
    write_json(args.out, document)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
