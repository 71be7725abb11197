"""``make demo-handover``: the live pipeline on a handover it has never seen, in 3-D with a UR5's joints.

The model is built from the committed handover bags (every family: one database for all tasks);
the person's movement comes from a demonstration generated with another seed, so neither its
handover point nor its timing is in the database. The nodes run as in ``make demo``
(``demo.run_live``). Writes ``handover.png`` (3-D: hand path, predicted hand paths, the tool path
by forward kinematics of the executed joints, the true tool path and handover point; and the
joints over time), ``handover.json`` (MSE, latency, the tool's final distance to the handover
point, live and offline) and the run bag under ``--out``; a failed or interrupted run leaves the
previous ones as they were. SIGINT (Ctrl-C) or SIGTERM ends it at any point with one line, its
nodes stopped, exit 130 or 143.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from hdb_collab.bags import BagError, bag_folders, put_in_place, staging_folder, write_demonstration_bag
from hdb_collab.core.atomic import write_text_atomically
from hdb_collab.datasets.handover import DEFAULT_SEED, FAMILIES, HUMAN_AXES, HandoverConfig, HandoverDemo, generate
from hdb_collab.demo import (
    LiveRun,
    PipelineResult,
    accounting_lines,
    add_method_arguments,
    check_default_bags,
    check_method_arguments,
    method_label,
    run_demo,
    run_live,
)
from hdb_collab.live.conversions import NS

UNSEEN_SEED = DEFAULT_SEED + 1000
BAGS = Path("bags/handover")  # the committed families, from the repository's root
START = 1_800_000_000  # stamps of the unseen demonstration, seconds since the epoch


def check_unseen_seed(seed: int) -> None:
    """``ValueError`` for the data set's own seed (its first reach of each family is in the model)
    and for a seed numpy's generator does not take."""
    if seed < 0:
        raise ValueError(f"seed {seed}: a seed is a non-negative integer")
    if seed == DEFAULT_SEED:
        raise ValueError(f"seed {seed} is the committed handover data set's: that handover is in the model")


def unseen_demonstration(family: str, seed: int = UNSEEN_SEED) -> HandoverDemo:
    """A handover of ``family`` drawn with a seed the committed data set was not made with."""
    check_unseen_seed(seed)
    demos = generate(HandoverConfig(demos_per_family=1), seed)
    return next(d for d in demos if d.family == family)


def tool_errors(live: LiveRun, demo: HandoverDemo) -> dict[str, float]:
    """Distance (m) of the tool to the handover point at the end: executed live, and offline."""
    robot = HandoverConfig().robot()
    return {
        "live_final_tool_error_m": float(np.linalg.norm(robot.tool_position(live.executed[-1]) - demo.handover_point)),
        "offline_final_tool_error_m": float(
            np.linalg.norm(robot.tool_position(live.offline[-1]) - demo.handover_point)
        ),
    }


def _figure(live: LiveRun, demo: HandoverDemo, errors: dict[str, float], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hdb_collab.evaluation.figures import save_figure

    robot = HandoverConfig().robot()
    run, result = live.run, live.result
    figure = plt.figure(figsize=(13, 5.5))
    ax = figure.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*demo.hand.T, color="0.75", lw=4, label="hand (true, before tracker noise)")
    ax.plot(*run.poses.T, color="k", lw=1, label="hand input (replayed poses)")
    for k, fraction in enumerate((0.2, 0.45, 0.7)):
        if run.human_paths:
            path = run.human_paths[int(fraction * (len(run.human_paths) - 1))]
            ax.plot(*path.T, "o-", ms=2, lw=1, color=f"C{k}", label=f"predicted hand path at {fraction:.0%}")
    ax.plot(*robot.tool_position(live.truth.robot).T, color="tab:green", lw=2, ls="--", label="true tool path")
    tool = robot.tool_position(live.executed)
    ax.plot(*tool.T, color="tab:red", lw=1.8, label="executed tool path (FK of the joints)")
    ax.scatter(*demo.handover_point, color="gold", edgecolor="k", s=80, label="handover point", depthshade=False)
    ax.scatter(*robot.base[:3, 3], color="tab:blue", marker="s", s=60, label="robot base", depthshade=False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_box_aspect(np.ptp(np.vstack([demo.hand, tool, robot.base[None, :3, 3]]), axis=0) + 0.05)
    ax.view_init(elev=20, azim=-65)  # the robot on the left, the person on the right
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(-0.05, 1.0))
    ax.set_title(f"tool ends {100 * errors['live_final_tool_error_m']:.1f} cm from the handover point")

    joints = figure.add_subplot(1, 2, 2)
    t_true = (live.truth.stamps - live.truth.stamps[0]) / NS
    first = int(np.searchsorted(run.joint_stamps, run.pose_stamps[0]))  # where ``executed`` begins
    t_exec = (run.joint_stamps[first : first + len(live.executed)] - run.pose_stamps[0]) / NS
    for j, name in enumerate(live.db.joint_names):
        joints.plot(t_true, live.truth.robot[:, j], color=f"C{j}", lw=2, alpha=0.4)
        joints.plot(t_exec, live.executed[:, j], color=f"C{j}", lw=1, label=name)
    joints.axvline(demo.hand_arrival, color="0.5", ls=":", label="hand arrives")
    joints.set_xlabel("time from the first pose (s)")
    joints.set_ylabel("joint position (rad): true (wide), executed (thin)")
    joints.legend(fontsize=7)
    figure.suptitle(
        f"live {result.method} pipeline, unseen {demo.family} handover: executed MSE {result.live_mse:.4f} "
        f"(offline {result.offline_mse:.4f}), latency median {result.latency_median_ms:.1f} ms"
    )
    save_figure(figure, png, dpi=110)


def run_handover(
    bags: Path,
    family: str,
    method: str,
    out: Path,
    domain: int,
    seed: int = UNSEEN_SEED,
    method_options: Sequence[str] = (),
) -> tuple[LiveRun, dict]:
    """Build from every family's bags under ``bags``, replay an unseen ``family`` handover, write figure and JSON."""
    training = bag_folders([bags])  # the families' folders, each a task (hidden folders are none)
    demo = unseen_demonstration(family, seed)
    out.mkdir(parents=True, exist_ok=True)
    # Kept per seed: a bag written for one seed must never be replayed for another. Written afresh
    # each run (what is replayed is what is scored against), beside its place and renamed into it
    # once complete: an interrupted write never looks like a finished bag.
    test_bag = out / "unseen" / f"seed_{seed}" / demo.demonstration.name.replace(":", "_").replace("#", "_")
    with staging_folder(test_bag) as stage:
        write_demonstration_bag(stage / test_bag.name, demo.demonstration, START * NS)
        put_in_place(stage / test_bag.name, test_bag, replace=True)
    with run_live(
        training,
        test_bag,
        out,
        domain,
        human_axes=HUMAN_AXES,
        method=method,
        method_options=method_options,
        label=f"handover:{family}",
    ) as (live, stage):
        errors = tool_errors(live, demo)
        summary = {
            **asdict(live.result),
            **errors,
            "seed": seed,
            "handover_point": demo.handover_point.tolist(),
            "training_bags": len(training),
        }
        _figure(live, demo, errors, stage / "handover.png")
        write_text_atomically(stage / "handover.json", json.dumps(summary, indent=2) + "\n")
    return live, summary


def _print_summary(args: argparse.Namespace, result: PipelineResult, summary: dict) -> None:
    print(f"unseen {args.family} handover (seed {args.seed}) replayed as {result.poses} poses, {method_label(result)}")
    print("\n".join(accounting_lines(result)))
    print(f"  executed joint MSE {result.live_mse:.4f} (offline closed loop {result.offline_mse:.4f})")
    print(
        f"  tool ends {100 * summary['live_final_tool_error_m']:.1f} cm from the handover point"
        f" (offline {100 * summary['offline_final_tool_error_m']:.1f} cm)"
    )
    if result.tasks_announced:
        print(f"  recognised task {result.tasks_announced[-1]!r} (announced on hdb/task: {result.tasks_announced})")
    print(f"  pose-to-trajectory latency median {result.latency_median_ms:.1f} ms, p99 {result.latency_p99_ms:.1f} ms")
    print(f"wrote {args.out / 'handover.png'}, {args.out / 'handover.json'} and the run bag {args.out / 'run'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hdb_collab.demo_handover", description=__doc__.splitlines()[0])
    parser.add_argument("--bags", type=Path, default=BAGS, help="folder of the families' bag folders")
    parser.add_argument("--family", choices=[f.name for f in FAMILIES], default="chest")
    add_method_arguments(parser, "hdb_track", "ip answers best offline but cannot keep up with 100 Hz live")
    parser.add_argument("--seed", type=int, default=UNSEEN_SEED, help="seed of the unseen demonstration")
    parser.add_argument("--out", type=Path, default=Path("results/demo_handover"))
    args = parser.parse_args(argv)
    check_method_arguments(parser, args)
    try:
        check_unseen_seed(args.seed)
    except ValueError as error:
        parser.error(f"--{error}")
    check_default_bags(parser, args.bags, BAGS)
    try:
        bag_folders([args.bags])
    except BagError as error:
        parser.error(f"--bags: {error}")

    def run(domain: int) -> None:
        live, summary = run_handover(args.bags, args.family, args.method, args.out, domain, args.seed, args.option)
        _print_summary(args, live.result, summary)

    return run_demo(parser, args.out, run)


if __name__ == "__main__":
    sys.exit(main())
