"""Hyper-parameter search by the evaluation's own LOOCV on the default pairs (docs/EVALUATION.md, "Hyper-parameters").

Every configuration of a method's grid is evaluated on all default pairs and folds (paper
protocol, recorded timing unless told otherwise) and scored by its mean MSE over pairs, folds and
conditions. This is selection on the very pairs that are reported, so the best score is
optimistic; the nested estimate (each pair scored with the configuration chosen on the other nine)
says by how much. Writes ``docs/tuning/tune_<grid>_<timing>_<protocol>.json``.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import time
from pathlib import Path

import numpy as np

from hdb_collab.core import strict_json
from hdb_collab.core.atomic import write_text_atomically
from hdb_collab.core.methods import make_method, method_arguments
from hdb_collab.evaluation.runner import PROTOCOLS, EvaluationConfig, evaluate

# Searched in stages: a grid, then a refinement around its best with the other values held there.
GRIDS = {
    "ip": {
        "n_basis": [10, 20, 30],
        "ridge": [0.3, 1.0, 3.0],
        "observation_noise": [0.1, 0.3, 1.0, 3.0],
        "duration_margin": [0.05, 0.2, 0.35, 0.5],
    },
    "ip-refine": {
        "n_basis": [20],
        "ridge": [1.0],
        "observation_noise": [1.0],
        "duration_margin": [0.5, 0.75, 0.9],
        "dtw_points": [100, 200, 400],
    },
    # Final stage, scored in both protocols (--protocol both): the paper protocol's true robot state
    # hides phase errors, so it cannot tell the DTW bound (or a tree's timing) apart on its own.
    "ip-final": {
        "n_basis": [20],
        "ridge": [1.0],
        "observation_noise": [0.3, 1.0],
        "duration_margin": [0.05, 0.1, 0.2, 0.35, 0.5],
    },
    # Not a selection: how IP fares as its DTW bound is nearly removed (run with --protocol closed_loop).
    "ip-bound": {
        "n_basis": [20],
        "ridge": [1.0],
        "observation_noise": [1.0],
        "duration_margin": [0.2, 0.5, 0.75, 0.9],
    },
    "hdb": {
        "min_node_size": [20, 60, 200],
        "max_levels": [4, 5, 6, 7, 8, 10],
        "variability_threshold": [0.05, 0.15],
    },
    "hdb-refine": {
        "min_node_size": [100, 200, 400],
        "max_levels": [7, 8, 10, 12],
        "variability_threshold": [0.15, 0.25, 0.35],
    },
    "hdb-recognition": {
        "min_node_size": [200],
        "max_levels": [7],
        "variability_threshold": [0.15],
        "window": [4, 8, 16],
        "transition_weight": [0.0, 0.5, 1.0, 2.0],
        "cut_off": [0.5, 2.0, 8.0],
        "start_level": [1, 3],
    },
    "hdb-final": {
        "min_node_size": [60, 200],
        "max_levels": [7, 8, 10],
        "variability_threshold": [0.15],
    },
    # hdb_track's settings that no inner leave-one-out chooses (run with --protocol both): how
    # sharply the tracked demonstrations are weighted, and how strongly the human movement conditions.
    "hdb_track": {
        "sharpness": [1.0, 3.0, 10.0],
        "emission_scale": [0.7, 1.0, 1.4],
        "human_noise": [0.1, 0.3, 1.0],
    },
    # Its alignment model and the conditioning's shrinkage.
    "hdb_track-alignment": {
        "start_spread": [0.02, 0.05, 0.1],
        "step_log_probs": [(-2.0, 0.0, -2.0), (-1.0, 0.0, -1.0), (-0.5, 0.0, -0.5)],
        "condition_ridge": [0.03, 0.1, 0.3],
    },
}


def factory(method: str, parameters: dict):
    """A picklable constructor of ``method`` with ``parameters`` set on its configuration classes."""
    arguments = method_arguments(method, [f"{name}={value!r}" for name, value in parameters.items()])
    return functools.partial(make_method, method, **arguments)


def nested_estimate(scores: np.ndarray) -> tuple[float, list[int]]:
    """Mean over pairs of each pair's score under the configuration best on the other pairs."""
    chosen = []
    for pair in range(scores.shape[1]):
        others = np.delete(scores, pair, axis=1).mean(axis=1)
        chosen.append(int(np.argmin(others)))
    return float(np.mean([scores[c, p] for p, c in enumerate(chosen)])), chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("grid", choices=sorted(GRIDS), help="a grid name; its method is the part before the first '-'")
    parser.add_argument("--timing", default="recorded")
    parser.add_argument(
        "--protocol",
        choices=[*PROTOCOLS, "both"],
        default="paper",
        help="both: a configuration's score is the mean of its two protocols' scores",
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent.parent / "docs" / "tuning")
    args = parser.parse_args(argv)

    grid, method = GRIDS[args.grid], args.grid.partition("-")[0]
    protocols = PROTOCOLS if args.protocol == "both" else (args.protocol,)
    configurations = [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]
    pairs = EvaluationConfig().pairs
    entries = []
    for i, parameters in enumerate(configurations):
        start = time.perf_counter()
        per_pair = {}
        for protocol in protocols:
            config = EvaluationConfig(methods=(method,), timing=args.timing, protocol=protocol)
            results = evaluate(config, {method: factory(method, parameters)}, jobs=args.jobs, progress=False)
            per_pair[protocol] = {
                pair: {
                    str(c): float(
                        np.mean([r["mse"] for r in results.runs if r["pair"] == pair and r["condition"] == c])
                    )
                    for c in config.conditions
                }
                for pair in pairs
            }
        by_protocol = {p: float(np.mean([list(v.values()) for v in per_pair[p].values()])) for p in protocols}
        score = float(np.mean(list(by_protocol.values())))
        entries.append({"parameters": parameters, "score": score, "scores": by_protocol, "per_pair": per_pair})
        print(
            f"[{i + 1}/{len(configurations)}] {parameters} -> {score:.3f} {by_protocol} "
            f"({time.perf_counter() - start:.0f} s)",
            flush=True,
        )

    # (configuration, pair): mean over conditions and protocols.
    scores = np.array(
        [[np.mean([list(e["per_pair"][p][pair].values()) for p in protocols]) for pair in pairs] for e in entries]
    )
    best = int(np.argmin(scores.mean(axis=1)))
    nested, chosen = nested_estimate(scores)
    document = {
        "method": method,
        "grid_name": args.grid,
        "timing": args.timing,
        "protocol": args.protocol,
        "grid": grid,
        "best": entries[best]["parameters"],
        "best_score": float(scores[best].mean()),
        "nested_leave_one_pair_out": nested,
        "nested_choices": [entries[c]["parameters"] for c in chosen],
        "entries": sorted(entries, key=lambda e: e["score"]),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"tune_{args.grid}_{args.timing}_{args.protocol}.json"
    write_text_atomically(path, strict_json.dumps(document, indent=1))
    print(f"best {document['best']} -> {document['best_score']:.3f}; nested estimate {nested:.3f} -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
