"""LOOCV of ip_mixture's task-scoring noise: task accuracy on the ten default pairs in one database.

Each of the 70 demonstrations is left out of ``load_tasks(DEFAULT_PAIRS)``, the mixture is
fitted on the other 69 with each ``selection_noise`` given (a fraction of the pooled human std),
and the left-out human movement is streamed, as the runner streams it, up to each condition. Prints the accuracy per
condition; docs/HDB_TRACK.md quotes it. ``python bench/tune_mixture.py 0.03 0.1 0.3 1.0``.
"""

from __future__ import annotations

import argparse

import numpy as np

from hdb_collab.core.interaction_primitives import IPMixture
from hdb_collab.datasets import load_tasks
from hdb_collab.evaluation.runner import DEFAULT_PAIRS, StreamFeed, condition_samples


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("noise", nargs="+", type=float, help="selection_noise values")
    parser.add_argument("--conditions", nargs="+", type=float, default=[5, 10, 25, 50, 90])
    args = parser.parse_args(argv)
    demos = load_tasks(list(DEFAULT_PAIRS))
    for noise in args.noise:
        hits = np.zeros(len(args.conditions))
        for i, test in enumerate(demos):
            mixture = IPMixture(selection_noise=noise).fit(demos[:i] + demos[i + 1 :])
            feed = StreamFeed(mixture, test)  # the runner's front end: positions stamped k t_D
            targets = condition_samples(args.conditions, len(test))
            for k in range(max(targets) + 1):
                feed.push(k)
                if k in targets:
                    hits[targets.index(k)] += mixture.predict(test.robot[k]).task == test.task
        accuracy = ", ".join(f"{c:g} %: {100 * h / len(demos):.1f}" for c, h in zip(args.conditions, hits, strict=True))
        print(f"selection_noise {noise:g}: task accuracy {accuracy}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
