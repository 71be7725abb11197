"""Evidence for the docs: the folds where a method fails worst, with every method's answers drawn.

Reads a results.json written by ``hdb_evaluate`` (paper protocol), picks the ``--count`` folds
with the largest mean MSE of ``--method`` over the conditions, replays them exactly as the runner
does (same stream, same synthesis) and draws the true robot remainder, the answer's via points and
the synthesised trajectory at each condition. One PNG per fold.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hdb_collab.core import strict_json  # noqa: E402
from hdb_collab.core.methods import make_method  # noqa: E402
from hdb_collab.core.metrics import arc_length_mse  # noqa: E402
from hdb_collab.datasets import load_pair  # noqa: E402
from hdb_collab.evaluation.figures import save_figure  # noqa: E402
from hdb_collab.evaluation.runner import StreamFeed, answer, condition_samples  # noqa: E402


def worst_folds(
    document: dict, method: str, count: int, against: str | None = None, at: float | None = None
) -> list[tuple[str, int, float]]:
    """``(pair, fold, score)`` of the ``count`` folds where ``method`` is worst: by its mean MSE over the
    conditions (only condition ``at`` if given), or with ``against`` by how much it loses to that method."""
    totals: dict[tuple[str, int], float] = {}  # method's MSE minus against's, summed over the conditions
    conditions: dict[tuple[str, int], int] = {}
    for run in document["runs"]:
        sign = 1.0 if run["method"] == method else -1.0 if run["method"] == against else 0.0
        if sign and (at is None or run["condition"] == at):
            key = (run["pair"], run["fold"])
            totals[key] = totals.get(key, 0.0) + sign * run["mse"]
            conditions[key] = conditions.get(key, 0) + (sign > 0)
    ranked = sorted(
        ((pair, fold, total / conditions[pair, fold]) for (pair, fold), total in totals.items()), key=lambda r: -r[2]
    )
    return ranked[:count]


def draw_fold(pair: str, fold: int, methods: list[str], conditions: list[float], timing: str, path: Path) -> Path:
    demos = load_pair(pair, timing)
    test, training = demos[fold], [d for i, d in enumerate(demos) if i != fold]
    targets = condition_samples(conditions, len(test))
    figure, axes = plt.subplots(
        len(methods), len(conditions), figsize=(3.2 * len(conditions), 3.2 * len(methods)), squeeze=False
    )
    for row, name in enumerate(methods):
        method = make_method(name).fit(training)
        feed = StreamFeed(method, test)
        for k in range(max(targets) + 1):
            feed.push(k)
            if k not in targets:
                continue
            ax = axes[row, targets.index(k)]
            trajectory, _, prediction = answer(method, test.robot[k], test.period)
            mse = arc_length_mse(trajectory.positions, test.robot_positions[k:])
            for demo in training:
                ax.plot(*demo.robot_positions.T, color="0.85", lw=0.8)
            ax.plot(*test.robot_positions[: k + 1].T, color="k", lw=0.8)
            ax.plot(*test.robot_positions[k:].T, color="k", lw=2, label="true remainder")
            ax.plot(*prediction.robot_path.points.T, ".", color="tab:orange", ms=3, label="answer path")
            ax.plot(*trajectory.positions.T, color="tab:red", lw=1.2, label="synthesised")
            ax.set_title(f"{name}, {conditions[targets.index(k)]:g} %: MSE {mse:.1f}", fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6, loc="best")
    figure.suptitle(f"{pair}, demo {fold} left out ({timing} timing); grey: training robot demos", fontsize=10)
    return save_figure(figure, path, dpi=80)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("results", type=Path, help="results.json of a paper-protocol run")
    parser.add_argument("--method", default="hdb")
    parser.add_argument("--against", help="rank folds by how much --method loses to this method")
    parser.add_argument("--draw", nargs="+", help="methods drawn (default: every method of the run)")
    parser.add_argument("--count", type=int, default=2)
    parser.add_argument("--rank-at", type=float, help="rank folds at this condition only (default: all)")
    parser.add_argument("--conditions", nargs="+", type=float, default=[5, 15, 25, 50, 75])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    args = parser.parse_args(argv)
    document = strict_json.loads(args.results.read_text())
    args.out.mkdir(parents=True, exist_ok=True)
    what = f"{args.method} MSE" + (f" minus {args.against}'s" if args.against else "")
    what += f" at {args.rank_at:g} %" if args.rank_at is not None else ""
    for pair, fold, score in worst_folds(document, args.method, args.count, args.against, args.rank_at):
        path = args.out / f"fold_{document['timing']}_{pair.replace(':', '-')}_{fold}_{args.method}.png"
        draw_fold(pair, fold, args.draw or document["methods"], args.conditions, document["timing"], path)
        print(f"{pair} fold {fold}: mean {what} {score:.1f} -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
