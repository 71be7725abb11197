"""``make demo``: the live pipeline on LASA demonstration bags, as real processes on one ROS domain.

hdb_builder builds the model from 6 of a pair's 7 bags; hdb_recogniser, hdb_synthesiser and
hdb_sim_robot start; hdb_replay plays the 7th demonstration's human poses (restamped to now) while
hdb_record records what the graph did. The robot starts at the true robot's first position and
moves only as the trajectories make it. Writes ``demo.png`` (human input, predicted human paths,
executed and true robot paths), ``demo.json`` (MSE, latency) and the run bag under ``--out``.
The same run without ROS (``closed_loop``) gives the offline MSE it is compared with. The model,
the recording, the figure and the JSON are made in a hidden folder in ``--out`` and replace the
previous run's all together once written: a failed or interrupted run leaves the previous results
as they were. SIGINT (Ctrl-C) or SIGTERM ends it at any point with one line, its nodes stopped,
exit 130 or 143 (128 + the signal's number, as a shell reports a command the signal killed).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hdb_collab.bags import (
    BagError,
    RecordedDemonstration,
    bag_folders,
    put_in_place,
    read_demonstration,
    staging_folder,
)
from hdb_collab.core import HierarchicalDatabase, RecognitionConfig
from hdb_collab.core.atomic import made_folder, remove_empty, write_text_atomically
from hdb_collab.core.methods import METHODS
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.core.stop_signals import Interrupted, held_signals, stop_on_signals
from hdb_collab.live.accounting import recogniser_counts, synthesiser_counts, unaccounted
from hdb_collab.live.closed_loop import run_closed_loop
from hdb_collab.live.conversions import NS
from hdb_collab.live.planning import DEFAULT_OUTPUT_PERIOD
from hdb_collab.live.processes import ProcessError, ProcessGroup, node_command, ros_domain
from hdb_collab.live.recognition import LiveModel, check_method_options, expected_updates
from hdb_collab.live.recorded_run import TOPICS, RecordedRun

SETTLE = 2.0  # seconds the robot is given after the last pose to finish its last trajectory
BAGS = Path("bags/GShape_JShape")  # the committed pair, from the repository's root


@dataclass
class PipelineResult:
    pair: str
    left_out: int
    poses: int
    window_updates: int
    paths: int
    trajectories: int
    missing_paths: int  # window updates (after the first answer) with no robot path
    missing_trajectories: int  # robot paths with no joint trajectory
    recogniser: dict[str, int] = field(default_factory=dict)  # its closing counts (``live.accounting``)
    synthesiser: dict[str, int] = field(default_factory=dict)
    method: str = "hdb"
    method_options: list[str] = field(default_factory=list)  # the method's hyper-parameters set, field=value
    invalid: list[str] = field(default_factory=list)
    live_mse: float = float("nan")
    offline_mse: float = float("nan")
    latency_median_ms: float = float("nan")
    latency_p99_ms: float = float("nan")
    latency_max_ms: float = float("nan")
    tasks_announced: list[str] = field(default_factory=list)  # hdb/task, in order: the recognised task's changes
    seconds: float = 0.0


@dataclass(frozen=True, eq=False)
class LiveRun:
    """One live run and what it is judged against: the recording, the left-out demo, the offline loop."""

    result: PipelineResult
    run: RecordedRun
    truth: RecordedDemonstration
    executed: np.ndarray  # (K, J) joints the robot published from the first to the last pose + SETTLE
    offline: np.ndarray  # (K', J) the same loop run offline (``closed_loop``)
    db: HierarchicalDatabase


@contextmanager
def run_live(
    training: Sequence[Path],
    test_bag: Path,
    out: Path,
    domain: int,
    *,
    human_axes: Sequence[str] = ("x", "y"),
    method: str = "hdb",
    method_options: Sequence[str] = (),
    label: str = "",
    left_out: int = -1,
    timeout: float = 120.0,
) -> Iterator[tuple[LiveRun, Path]]:
    """Build from ``training`` bags, run the graph on ``test_bag``'s human, analyse the recording;
    yields the run and the hidden folder in ``out`` holding its model and recording, for the
    caller's figure and summary.

    Once the block ends, everything in that folder replaces what has its name in ``out``
    (``model.hdb``, the run bag ``run``, the caller's files) all together: a stop signal waits until
    the last is in place. A failure or a stop anywhere before leaves the previous run's as they were
    (the figure written after the model and the bag were in place left a new bag beside an old figure)."""
    started = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    truth = read_demonstration(test_bag, human_axes=tuple(human_axes))
    with staging_folder(out / "run") as stage:
        model_path, recording = (stage / "model.hdb").absolute(), stage / "run"
        with ProcessGroup(domain, out / "logs") as group:
            group.run(
                "hdb_builder",
                node_command(
                    "builder",
                    "--ros-args",
                    "-p",
                    f"demonstrations:={[str(b) for b in training]}",
                    "-p",
                    f"human_axes:={list(human_axes)}",  # quoted: YAML reads a bare y as a boolean
                    "-p",
                    f"output:={model_path}",
                ),
                timeout,
            )
            db = HierarchicalDatabase.load(model_path)
            start = ", ".join(repr(float(p)) for p in truth.robot[0])
            options = ", ".join("'" + o.replace("'", "''") + "'" for o in method_options)  # YAML strings
            group.start(
                "hdb_recogniser",
                node_command(
                    "recogniser",
                    "--ros-args",
                    "-p",
                    f"model_path:={model_path}",
                    "-p",
                    f"method:={method}",
                    *(("-p", f"method_options:=[{options}]") if method_options else ()),
                ),
            )
            group.start("hdb_synthesiser", node_command("synthesiser"))
            group.start(
                "hdb_sim_robot",
                node_command(
                    "sim_robot",
                    "--ros-args",
                    "-p",
                    f"joint_names:={list(db.joint_names)}",
                    "-p",
                    f"initial_positions:=[{start}]",
                ),
            )
            group.start("hdb_record", node_command("record", str(recording), "--topics", *TOPICS))
            group.wait_for_log("hdb_recogniser", "using model", timeout)  # a method other than hdb is fitted first
            _wait_for_graph(domain, timeout)
            group.run(
                "hdb_replay",
                node_command("replay", str(test_bag), "--topics", "/human/pose", "--restamp", "--subscribers", "2"),
                timeout,
            )
            time.sleep(SETTLE)  # the robot finishes its last trajectory; nothing is discovered here
            group.stop("hdb_record")
            for name in ("hdb_recogniser", "hdb_synthesiser", "hdb_sim_robot"):
                if not group.alive(name):
                    raise ProcessError(f"{name} died during the run:\n{group.log(name)}")
        run = RecordedRun.read(recording, tuple(db.human_axes), tuple(db.joint_names))
        window = RecognitionConfig().window
        no_path, no_trajectory = run.missing_updates(db.t_D, window)
        latencies = run.latencies() * 1e3
        executed = run.executed(int(run.pose_stamps[0]), int(run.pose_stamps[-1] + SETTLE * NS))
        offline = run_closed_loop(
            LiveModel.of(db, method, RecognitionConfig(), options=method_options),
            truth.stamps,
            truth.human,
            truth.robot[0],
            DEFAULT_OUTPUT_PERIOD,
        )
        result = PipelineResult(
            pair=label or test_bag.parent.name,
            left_out=left_out,
            poses=len(run.pose_stamps),
            window_updates=int(np.sum(expected_updates(run.pose_stamps, db.t_D, window))),
            paths=len(run.path_stamps),
            trajectories=len(run.trajectory_stamps),
            missing_paths=len(no_path),
            missing_trajectories=len(no_trajectory),
            recogniser=_closing_counts(recogniser_counts, out / "logs" / "hdb_recogniser.log"),
            synthesiser=_closing_counts(synthesiser_counts, out / "logs" / "hdb_synthesiser.log"),
            method=method,
            method_options=list(method_options),
            invalid=run.invalid_trajectories(tuple(db.joint_names))[:20],
            live_mse=arc_length_mse(executed, truth.robot) if len(executed) else float("nan"),
            offline_mse=arc_length_mse(offline.positions, truth.robot),
            latency_median_ms=float(np.median(latencies)) if latencies.size else float("nan"),
            latency_p99_ms=float(np.percentile(latencies, 99)) if latencies.size else float("nan"),
            latency_max_ms=float(np.max(latencies)) if latencies.size else float("nan"),
            tasks_announced=run.tasks,
            seconds=time.monotonic() - started,
        )
        yield LiveRun(result, run, truth, executed, offline.positions, db), stage
        with held_signals():
            for made in sorted(stage.iterdir()):
                put_in_place(made, out / made.name, replace=True)


def run_pipeline(
    pair_bags: Path,
    left_out: int,
    out: Path,
    domain: int,
    timeout: float = 120.0,
    *,
    method: str = "hdb",
    method_options: Sequence[str] = (),
) -> tuple[PipelineResult, RecordedRun]:
    """``make demo``: build from all of a pair's bags but ``left_out``, run it live, write the figure and JSON."""
    bags = bag_folders([pair_bags])
    if not 0 <= left_out < len(bags):
        raise ValueError(
            f"left_out must index one of the {len(bags)} bags of {pair_bags} (0-{len(bags) - 1}), got {left_out}"
        )
    training = [b for i, b in enumerate(bags) if i != left_out]
    with run_live(
        training,
        bags[left_out],
        out,
        domain,
        method=method,
        method_options=method_options,
        label=pair_bags.name,
        left_out=left_out,
        timeout=timeout,
    ) as (live, stage):
        _figure(live, stage / "demo.png")
        write_text_atomically(stage / "demo.json", json.dumps(asdict(live.result), indent=2) + "\n")
    return live.result, live.run


def _closing_counts(read, log: Path) -> dict[str, int]:
    try:
        return read(log.read_text(errors="replace"))
    except ValueError as error:
        raise ProcessError(f"{log.stem} did not account for its work: {error}") from None


_COLOURS = re.compile(r"\x1b\[[0-9;]*m")
# A logged error, or the exception line that ends a Python traceback.
_ERROR_LINE = re.compile(r"\[(ERROR|FATAL)\]|^[A-Za-z_][\w.]*(Error|Exception|Interrupt|Exit)\b")


def process_failure(error: ProcessError) -> str:
    """A failed child in one line: what became of it and the last error line of its log's tail (a
    logged error, a traceback's exception), else the tail's last line; colours removed."""
    head, _, log = str(error).partition("\n")
    lines = [line for line in (_COLOURS.sub("", raw).strip() for raw in log.splitlines()) if line]
    errors = [line for line in lines if _ERROR_LINE.search(line)]
    last = (errors or lines or [""])[-1]
    return f"{head.rstrip(':')}: {last}" if last else head.rstrip(":")


def check_default_bags(parser: argparse.ArgumentParser, bags: Path, default: Path) -> None:
    """The default ``--bags`` are the repository's: away from its root, a usage error that says so."""
    if bags == default and not default.exists():
        parser.error(f"--bags: there is no {default} here: run from the repository's root or give --bags")


def run_demo(parser: argparse.ArgumentParser, out: Path, run: Callable[[int], None]) -> int:
    """A demo's main once its arguments are checked: ``run(domain)`` on a ROS domain of its own, into
    ``out`` (``prepared_out``). What the data or a node refuses is a usage error; a stop signal ends
    it with one line and 130 or 143, its nodes stopped and its hidden folders removed by then, ``out``
    holding the last finished run's results (``run_live`` puts a run's in place all at once)."""
    with prepared_out(parser, out), stop_on_signals() as requested:
        try:
            with requested.raising(Interrupted), ros_domain() as domain:
                run(domain)
        except (ValueError, BagError) as error:
            parser.error(str(error))
        except ProcessError as error:
            parser.error(process_failure(error))
        except Interrupted as stop:
            print(
                f"{parser.prog}: interrupted by {stop.name}: the nodes are stopped, {out} keeps the last finished "
                "run's results",
                file=sys.stderr,
            )
            return stop.exit_code
    return 0


@contextmanager
def prepared_out(parser: argparse.ArgumentParser, out: Path) -> Iterator[None]:
    """A usage error unless ``out`` is a folder this process can write in (made if missing), before
    anything runs; the folders made are taken away again if the run leaves them empty (a usage
    error found later, a failure, a stop: a bad ``--left-out`` left an empty ``--out``)."""
    try:
        made = made_folder(out)
    except ValueError as error:
        parser.error(f"--out {out}: {error}")
    try:
        yield
    finally:
        remove_empty(made)


def add_method_arguments(parser: argparse.ArgumentParser, default: str, note: str) -> None:
    """``--method`` and ``--option``: which registered method the recogniser runs, with which hyper-parameters."""
    parser.add_argument(
        "--method", default=default, choices=sorted(METHODS), help=f"registered method the recogniser runs ({note})"
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a hyper-parameter of the method (repeatable), e.g. --option blend_tasks=1",
    )


def check_method_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse unusable ``--option`` settings before anything is built, by the recogniser's own rule
    (it would refuse them once the model is built, hdb's own settings too)."""
    try:
        check_method_options(args.method, args.option)
    except ValueError as error:
        parser.error(f"--option: {error}")


def method_label(result: PipelineResult) -> str:
    """``method NAME (FIELD=VALUE, ...)`` for a summary line."""
    options = f" ({', '.join(result.method_options)})" if result.method_options else ""
    return f"method {result.method}{options}"


def accounting_lines(result: PipelineResult) -> list[str]:
    """What became of every window update and every path, as the nodes counted it (for the summary)."""
    r, s = result.recogniser, result.synthesiser
    return [
        f"  {result.window_updates} window updates -> {result.paths} robot paths -> {result.trajectories} trajectories,"
        f" {len(result.invalid)} invalid",
        f"  recogniser: {r['published']} updates answered, {r['superseded']} superseded by a newer pose (newest wins),"
        f" {r['withheld']} withheld (low confidence), {r['failed']} failed, {r['unsent']} unsent at shutdown,"
        f" {unaccounted(r)} lost; {r['overflowed']} poses dropped by a full queue (oldest first)",
        f"  synthesiser: {s['received']} paths -> {s['published']} trajectories, {s['superseded']} paths superseded"
        f" by a newer one, {s['rejected']} refused as unsafe, {s['no_start']} without a known start,"
        f" {s['too_old']} too old (max_path_age), {s['malformed']} malformed, {s['unsent']} unsent at shutdown",
    ]


def _wait_for_graph(domain: int, timeout: float) -> None:
    """Every subscriber of the pipeline is discovered before the first pose is played."""
    from hdb_collab.nodes.probe import GraphProbe

    with GraphProbe(domain) as probe:
        for topic, count in (
            ("/human/pose", 1),  # recogniser (the recorder subscribes once the replay publishes)
            ("/hdb/robot_path", 2),  # synthesiser, recorder
            ("/hdb/human_path", 1),  # recorder
            ("/joint_trajectory", 2),  # sim robot, recorder
            ("/joint_states", 3),  # synthesiser, recogniser, recorder
        ):
            probe.wait_for_subscribers(topic, count, timeout)


def _figure(live: LiveRun, png: Path) -> None:
    run, truth, executed, offline, result = live.run, live.truth, live.executed, live.offline, live.result
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hdb_collab.evaluation.figures import save_figure

    figure, (human_ax, robot_ax) = plt.subplots(1, 2, figsize=(11, 4.8))
    human_ax.plot(*truth.human.T, color="0.8", lw=4, label="human demonstration")
    human_ax.plot(*run.poses.T, color="k", lw=1.2, label="human input (replayed poses)")
    for k, fraction in enumerate((0.2, 0.45, 0.7)):
        if run.human_paths:
            path = run.human_paths[int(fraction * (len(run.human_paths) - 1))]
            human_ax.plot(*path.T, "o-", ms=3, lw=1, color=f"C{k}", label=f"predicted human path at {fraction:.0%}")
    human_ax.set_title("human (x, y)")
    robot_ax.plot(*truth.robot.T, color="k", lw=2, label="true robot path")
    robot_ax.plot(
        *offline.T, color="tab:green", lw=1, ls="--", label=f"offline closed loop (MSE {result.offline_mse:.2f})"
    )
    if len(executed):
        robot_ax.plot(*executed.T, color="tab:red", lw=1.5, label=f"executed robot path (MSE {result.live_mse:.2f})")
    robot_ax.set_title("robot (joint_1, joint_2)")
    for ax in (human_ax, robot_ax):
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7, loc="best")
    figure.suptitle(
        f"live {result.method} pipeline, {result.pair} demo {result.left_out} left out: pose-to-trajectory latency "
        f"median {result.latency_median_ms:.1f} ms, p99 {result.latency_p99_ms:.1f} ms"
    )
    save_figure(figure, png, dpi=110)


def _print_summary(args: argparse.Namespace, result: PipelineResult) -> None:
    print(f"{result.pair}, demonstration {result.left_out} replayed as {result.poses} poses, {method_label(result)}")
    print("\n".join(accounting_lines(result)))
    print(f"  executed robot path MSE {result.live_mse:.3f} (offline closed loop {result.offline_mse:.3f})")
    print(
        f"  pose-to-trajectory latency median {result.latency_median_ms:.1f} ms, p99 {result.latency_p99_ms:.1f} ms,"
        f" max {result.latency_max_ms:.1f} ms"
    )
    print(f"wrote {args.out / 'demo.png'}, {args.out / 'demo.json'} and the run bag {args.out / 'run'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hdb_collab.demo", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--bags", type=Path, default=BAGS, help=f"a pair's bag folder (default: {BAGS}, from the repository's root)"
    )
    parser.add_argument("--left-out", type=int, default=6, help="index of the demonstration to replay")
    add_method_arguments(parser, "hdb", "hdb: the paper's")
    parser.add_argument("--out", type=Path, default=Path("results/demo"))
    args = parser.parse_args(argv)
    check_method_arguments(parser, args)
    check_default_bags(parser, args.bags, BAGS)

    def run(domain: int) -> None:
        result, _ = run_pipeline(
            args.bags, args.left_out, args.out, domain, method=args.method, method_options=args.option
        )
        _print_summary(args, result)

    return run_demo(parser, args.out, run)


if __name__ == "__main__":
    sys.exit(main())
