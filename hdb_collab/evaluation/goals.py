"""Goal errors: where each method's answer sends the robot, against where the demonstration ends.

What the person decides in the coupled LASA pairs and the handovers is the robot's goal, so this
measures it directly. Per left-out demonstration (leave-one-out within a spec, every method):

- ``answer_error``: the answer given when half of the human movement has been observed (a
  handover: the instant ``hand_start + (hand_arrival - hand_start) / 2``; a LASA pair: half the
  demo), from the robot's true state then (the runner's paper protocol at that condition): the
  distance of its goal to the true final robot position, in the task space: the UR5's tool
  (forward kinematics; the true one is on the handover point) for a handover, the two "joints"
  for LASA; ``answer_mse`` is its arc-length MSE;
- ``closed_error``, ``closed_mse``: the same answer in closed loop, from the simulated robot's own
  state then (the runner's closed-loop protocol);
- ``executed_error``: where the closed-loop robot ends after the whole movement, and
  ``executed_mse``, the runner's arc-length MSE of the executed joints.

``python -m hdb_collab.evaluation.goals`` writes ``goals.json`` and prints the table docs/HDB_TRACK.md
shows. Recorded timing only: the handover instants are the generator's.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from hdb_collab.core import strict_json
from hdb_collab.core.atomic import made_folder, remove_empty, write_text_atomically
from hdb_collab.core.demonstrations import Demonstration
from hdb_collab.core.methods import METHODS
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.core.stop_signals import Interrupted, stop_on_signals
from hdb_collab.datasets import load_pair
from hdb_collab.datasets.handover import PREFIX, SPECS, HandoverConfig, HandoverDemo, generated
from hdb_collab.evaluation.cli import check_run
from hdb_collab.evaluation.runner import PROTOCOLS, EvaluationConfig, run_closed_loop, run_in_workers, run_paper

TOLERANCE = 0.03  # metres: the handover target's "within 3 cm"


def half_way(demo: HandoverDemo, period: float) -> int:
    """Sample index at which half of the hand's movement has been observed."""
    return int(round((demo.hand_start + 0.5 * (demo.hand_arrival - demo.hand_start)) / period))


def task_setting(spec: str, test: Demonstration) -> tuple[int, Callable[[np.ndarray], np.ndarray]]:
    """The sample at half the human movement and the map from joints to the task space."""
    if spec.startswith(PREFIX):
        truth = {d.demonstration.name: d for d in generated()}[test.name]
        return half_way(truth, test.period), HandoverConfig().robot().tool_position
    return int(round(0.5 * (len(test) - 1))), np.asarray


class GoalRecorder:
    """A method that remembers the goal of each answer by how many states it had observed.

    A synthesised trajectory ends on its path's goal (``synthesise``), so the goal is where the
    answer sends the robot; the runner's protocols run unchanged around the recorder.
    """

    def __init__(self, method) -> None:
        self.method, self.name = method, method.name
        self.observed, self.goals = 0, {}

    def fit(self, demos) -> GoalRecorder:
        self.method.fit(demos)
        return self

    def reset(self) -> None:
        self.method.reset()
        self.observed = 0

    def observe(self, human_state: np.ndarray) -> None:
        self.method.observe(human_state)
        self.observed += 1

    def predict(self, robot_state: np.ndarray):
        prediction = self.method.predict(robot_state)
        self.goals[self.observed] = prediction.robot_path.goal
        return prediction


def fold_errors(spec: str, fold: int, methods: Sequence[str], update_every: int = 10) -> list[dict]:
    """Goal errors of every method on one left-out demonstration of ``spec``."""
    demos = load_pair(spec, "recorded")
    test = demos[fold]
    training = [d for i, d in enumerate(demos) if i != fold]
    k, task = task_setting(spec, test)
    target = task(test.robot_positions[-1])

    def miss(joints: np.ndarray) -> float:
        return float(np.linalg.norm(task(joints) - target))

    condition = 100.0 * k / (len(test) - 1)  # the runner's condition that observes samples 0..k
    rows = []
    with threadpool_limits(1):
        for name in methods:
            method = GoalRecorder(METHODS[name]()).fit(training)
            scores = {}
            for protocol in PROTOCOLS:
                config = EvaluationConfig(
                    pairs=(spec,),
                    conditions=(condition,),
                    methods=(name,),
                    protocol=protocol,
                    update_every=update_every,
                )
                if protocol == "paper":
                    (score,) = run_paper(method, test, config)
                else:
                    (score,), executed = run_closed_loop(method, test, config)
                scores[protocol] = (score.mse, method.goals[k + 1])
            rows.append(
                {
                    "spec": spec,
                    "fold": fold,
                    "demo": test.name,
                    "method": name,
                    "observed_percent": condition,
                    "answer_error": miss(scores["paper"][1]),
                    "answer_mse": scores["paper"][0],
                    "closed_error": miss(scores["closed_loop"][1]),
                    "closed_mse": scores["closed_loop"][0],
                    "executed_error": miss(executed[-1]),
                    "executed_mse": arc_length_mse(executed, test.robot_positions, config.arc_points),
                }
            )
    return rows


def _task_errors(task: tuple[str, int, tuple[str, ...]]) -> list[dict]:
    return fold_errors(*task)


def evaluate_goals(specs: Sequence[str], methods: Sequence[str], jobs: int = 1) -> list[dict]:
    """Every fold of every spec, folds in ``jobs`` processes (a stop ends them at once: ``run_in_workers``)."""
    tasks = [(spec, fold, tuple(methods)) for spec in specs for fold in range(len(load_pair(spec)))]
    return [row for rows in run_in_workers(_task_errors, tasks, jobs) for row in rows]


def goal_table(rows: list[dict], scale: float = 100.0, tolerance: float = TOLERANCE) -> str:
    """Per spec and method: median goal errors (times ``scale``: cm for metres) and the share within ``tolerance``."""
    lines = [
        f"| spec | method | answer at half the movement: median, within {scale * tolerance:g} | closed loop, same "
        "instant | executed end | executed MSE (mean) |",
        "|---|---|---|---|---|---|",
    ]
    for spec in dict.fromkeys(r["spec"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows):
            chosen = [r for r in rows if r["spec"] == spec and r["method"] == method]
            cells = []
            for key in ("answer_error", "closed_error", "executed_error"):
                values = np.array([r[key] for r in chosen])
                cells.append(f"{scale * np.median(values):.2f}, {np.mean(values <= tolerance):.0%}")
            mse = np.mean([r["executed_mse"] for r in chosen])
            lines.append(f"| {spec} | {method} | " + " | ".join(cells) + f" | {mse:.4f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--specs", nargs="+", default=list(SPECS), help="pair-like specs (default: the handovers)")
    parser.add_argument("--methods", nargs="+", default=["all"], help="registered methods or 'all'")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("results/goals.json"))
    parser.add_argument("--scale", type=float, default=100.0, help="table units per data unit (100: cm)")
    parser.add_argument("--tolerance", type=float, default=TOLERANCE, help="data units (default 3 cm)")
    args = parser.parse_args(argv)
    methods = sorted(METHODS) if args.methods == ["all"] else args.methods
    try:
        check_run(methods, args.specs, args.jobs)
    except ValueError as error:
        parser.error(str(error))
    try:
        made = made_folder(args.out.parent)  # before the work: found after it, the work was lost
    except ValueError as error:
        parser.error(f"--out {args.out}: {error}")
    with stop_on_signals() as requested:
        try:
            with requested.raising(Interrupted):
                rows = evaluate_goals(args.specs, methods, args.jobs)
        except Interrupted as stop:
            remove_empty(made)
            print(f"goals: interrupted by {stop.name}: nothing written", file=sys.stderr)
            return stop.exit_code
        document = {"specs": args.specs, "methods": methods, "rows": rows}  # a diverged answer's error: "NaN"
        write_text_atomically(args.out, strict_json.dumps(document, indent=1))
    print(goal_table(rows, args.scale, args.tolerance))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
