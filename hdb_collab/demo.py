"""``make demo``: build an HDB from 6 GShape:JShape demos, stream the 7th, answer at 10/25/50 %.

At each checkpoint the robot is at the left-out demo's true state (the paper's protocol); the
synthesised robot trajectory is plotted next to the true remainder and its arc-length MSE printed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, Recogniser, RecognitionConfig, synthesise
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.datasets import load_pair


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pair", default="GShape:JShape")
    parser.add_argument("--left-out", type=int, default=6, help="index of the demonstration to stream")
    parser.add_argument("--out", type=Path, default=Path("results/demo"))
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demos = load_pair(args.pair)
    test = demos[args.left_out]
    training = [d for i, d in enumerate(demos) if i != args.left_out]
    db = HierarchicalDatabase(DatabaseConfig()).fit(training)
    args.out.mkdir(parents=True, exist_ok=True)
    path = db.save(args.out / "model.hdb")
    print(f"built {args.pair} from {len(training)} demos: {db.depth} levels, {db.levels[-1].size} leaves -> {path}")

    recogniser = Recogniser(db, RecognitionConfig())
    checkpoints = {int(round(f * (len(test) - 1))): f for f in (0.10, 0.25, 0.50)}
    figure, axes = plt.subplots(1, len(checkpoints), figsize=(5 * len(checkpoints), 4.5), squeeze=False)
    for sample, state in enumerate(test.human):
        recogniser.observe(state)
        if sample not in checkpoints:
            continue
        result = recogniser.recognise()
        trajectory = synthesise(result.robot_path, test.robot_positions[sample], db.t_D)
        truth = test.robot_positions[sample:]
        mse = arc_length_mse(trajectory.positions, truth)
        print(
            f"{checkpoints[sample]:4.0%} observed: level {result.level}, path of {len(result.human_path)} nodes, "
            f"MSE {mse:.3f}"
        )
        ax = axes[0, list(checkpoints).index(sample)]
        ax.plot(*test.robot_positions.T, color="0.8", lw=4, label="true robot (whole)")
        ax.plot(*truth.T, color="k", lw=1.5, label="true remainder")
        ax.plot(*trajectory.positions.T, color="tab:red", lw=1.5, label="synthesised (DMP)")
        ax.plot(*result.robot_path.points.T, "o", color="tab:red", ms=3, alpha=0.5, label="robot path nodes")
        ax.set_title(f"{checkpoints[sample]:.0%} observed, MSE {mse:.2f}")
        ax.set_xlabel("joint_1")
        ax.set_ylabel("joint_2")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0, 0].legend(fontsize=7, loc="best")
    figure.suptitle(f"HDB on LASA {args.pair}, demo {args.left_out} left out")
    figure.tight_layout()
    png = args.out / "demo.png"
    figure.savefig(png, dpi=110)
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
