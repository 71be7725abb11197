"""Evidence for issue 8: how well can the task be told from the first part of a human movement?

The multi-task mode's targets ask for 90 % task accuracy at 10 % observed. This measures what a
direct classifier reaches on the same data and folds: each of the 70 demonstrations of the ten
default pairs (one common period, ``load_tasks``) is left out in turn, the first ``f`` % of its
human movement is compared with the same elapsed span of every other demonstration, time-scaled
by 0.6-1.6 (the pace of a person varies), in standardised positions and velocities, and the task
of the nearest is the answer (1-NN). It is not a bound, only a second opinion: a method that beats
it already uses the data well. Writes ``bench/results/task_ceiling.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from output import RESULTS, write_json

from hdb_collab.datasets.lasa import DEFAULT_PAIRS, load_tasks
from hdb_collab.evaluation.runner import condition_samples

SCALES = np.linspace(0.6, 1.6, 21)  # time scalings of the other demonstrations' spans


def spans(series: np.ndarray, samples: int) -> np.ndarray:
    """``series``' first ``(samples - 1) s`` samples resampled to ``samples`` points, per scale s:
    ``(len(SCALES), samples, d)``; a scaled series' velocities are divided by ``s``."""
    out = np.empty((SCALES.size, samples, series.shape[1]))
    index = np.arange(series.shape[0])
    for k, scale in enumerate(SCALES):
        t = np.linspace(0.0, min(series.shape[0] - 1, (samples - 1) * scale), samples)
        out[k] = np.stack([np.interp(t, index, column) for column in series.T], axis=1)
    return out


def accuracy(demos, features: str, condition: float) -> float:
    """1-NN leave-one-out task accuracy at ``condition`` % observed, from ``pos`` or ``pos+vel``."""
    columns = slice(None) if features == "pos+vel" else slice(0, None, 2)
    tasks = [d.task for d in demos]
    correct = 0
    for i, left_out in enumerate(demos):
        # Standardised as the other demonstrations are spread: the left-out one stays out of it.
        scale = np.vstack([d.human for j, d in enumerate(demos) if j != i]).std(axis=0)
        samples = condition_samples([condition], len(left_out.human))[0] + 1
        observed = (left_out.human[:samples] / scale)[:, columns]
        best: dict[str, float] = {}
        for j, other in enumerate(demos):
            if j == i:
                continue
            candidates = spans(other.human / scale, samples)
            candidates[:, :, 1::2] /= SCALES[:, None, None]  # a slower pace moves slower
            cost = float(np.min(np.mean(np.sum((candidates[:, :, columns] - observed) ** 2, axis=2), axis=1)))
            best[tasks[j]] = min(best.get(tasks[j], np.inf), cost)
        correct += min(best, key=best.get) == tasks[i]
    return 100.0 * correct / len(demos)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conditions", type=float, nargs="+", default=[5, 10, 15, 25, 50])
    parser.add_argument("--out", type=Path, default=RESULTS / "task_ceiling.json")
    args = parser.parse_args(argv)
    demos = load_tasks(DEFAULT_PAIRS)
    results = {"pairs": list(DEFAULT_PAIRS), "demonstrations": len(demos), "accuracy_percent": {}}
    for features in ("pos", "pos+vel"):
        results["accuracy_percent"][features] = {}
        for condition in args.conditions:
            value = accuracy(demos, features, condition)
            results["accuracy_percent"][features][f"{condition:g}%"] = value
            print(f"1-NN on {features}, {condition:g} % observed: {value:.1f} % of the tasks right", flush=True)
    write_json(args.out, results)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
