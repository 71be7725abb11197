"""``hdb_evaluate``: the paper's LOOCV comparison on LASA pairs or 3-D handovers, to results.json, CSV, figures.

``--out`` is made and checked writable before any fold runs. SIGINT (Ctrl-C) or SIGTERM ends the
evaluation at once, its workers with it: one line says so and what was written, and the exit code
is 130 or 143 (128 + the signal's number, as a shell reports a command the signal killed).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from hdb_collab.core.atomic import made_folder, remove_empty
from hdb_collab.core.methods import METHODS, make_method, method_arguments
from hdb_collab.core.stop_signals import Interrupted, stop_on_signals
from hdb_collab.datasets import DEFAULT_PAIRS, PAIR_SETS, TIMINGS, load_pair
from hdb_collab.datasets.handover import ALL, FAMILIES, PREFIX
from hdb_collab.datasets.lasa import COUPLED
from hdb_collab.evaluation.runner import DEFAULT_CONDITIONS, DEFAULT_METHODS, PROTOCOLS, EvaluationConfig, evaluate


def _percent(text: str) -> float:
    value = float(text)
    return int(value) if value.is_integer() else value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hdb_evaluate", description=__doc__)
    p.add_argument(
        "--pairs",
        nargs="+",
        default=list(DEFAULT_PAIRS),
        metavar="SPEC",
        help=(
            "what is evaluated, any of: HUMAN:ROBOT, a pair of two LASA shape names (e.g. GShape:JShape); "
            f"HUMAN:ROBOT@{COUPLED}, that pair with the robot's goal set by the person's movement; "
            f"{PREFIX}FAMILY ({', '.join(f.name for f in FAMILIES)}) or {PREFIX}{ALL}, the 3-D handovers of one "
            f"family or of every family in one set; {' or '.join(PAIR_SETS)}, a named set of LASA pairs "
            f"(default: the {len(DEFAULT_PAIRS)} pairs of the set default)"
        ),
    )
    p.add_argument(
        "--conditions",
        nargs="+",
        type=_percent,
        default=list(DEFAULT_CONDITIONS),
        metavar="PERCENT",
        help="observed percentages of the left-out human demonstration (default: "
        f"{' '.join(map(str, DEFAULT_CONDITIONS))})",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=list(DEFAULT_METHODS),
        metavar="NAME",
        help=f"registered methods ({', '.join(sorted(METHODS))}) or 'all' (default: {' '.join(DEFAULT_METHODS)})",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("results"),
        metavar="FOLDER",
        help="folder for results.json, results.csv and the figures (default: %(default)s, in the current folder)",
    )
    p.add_argument("--jobs", type=int, default=1, help="folds evaluated in parallel processes (default: %(default)s)")
    p.add_argument("--timing", choices=TIMINGS, default="recorded", help="the pairs' timing (default: %(default)s)")
    p.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default="paper",
        help="paper: the robot at the reference's state; closed_loop: where its answers took it (default: %(default)s)",
    )
    p.add_argument(
        "--update-every",
        type=int,
        default=10,
        metavar="N",
        help="closed loop: the method answers every N samples (default: %(default)s)",
    )
    p.add_argument(
        "--option",
        nargs=2,
        action="append",
        default=[],
        metavar=("METHOD", "FIELD=VALUE"),
        help="set a hyper-parameter of one method (repeatable), e.g. --option hdb_track blend_tasks=1",
    )
    p.add_argument(
        "--multi",
        action="store_true",
        help="one database of all the pairs' demonstrations: the method must recognise the task (pair)",
    )
    return p


def expand_pairs(names: Sequence[str]) -> list[str]:
    """``--pairs`` as pairs: a set's name (``PAIR_SETS``) stands for its pairs, in order."""
    for name in names:
        if ":" not in name and name not in PAIR_SETS:
            raise ValueError(f"--pairs {name}: neither a pair HUMAN:ROBOT nor a set of pairs ({', '.join(PAIR_SETS)})")
    return [pair for name in names for pair in PAIR_SETS.get(name, (name,))]


def check_run(methods: Sequence[str], specs: Sequence[str], jobs: int, timing: str = "recorded") -> None:
    """What an evaluation command refuses before it runs (``ValueError``, the reason for its usage
    error): a method not registered, a spec that loads no data, fewer than one job."""
    unknown = [name for name in methods if name not in METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; registered methods: {', '.join(sorted(METHODS))} or all")
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    for spec in specs:
        load_pair(spec, timing)  # DemonstrationError names an unknown shape or family


def configure(arguments: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[EvaluationConfig, dict]:
    """The evaluation the arguments ask for and its method factories; a usage error (exit 2) if refused."""
    methods = sorted(METHODS) if args.methods == ["all"] else args.methods
    try:
        config = EvaluationConfig(
            pairs=expand_pairs(args.pairs),
            conditions=args.conditions,
            methods=methods,
            timing=args.timing,
            protocol=args.protocol,
            update_every=args.update_every,
            multi=args.multi,
        )
        check_run(config.methods, config.pairs, args.jobs, config.timing)
        options: dict[str, list[str]] = {}
        for name, setting in args.option:
            if name not in config.methods:
                raise ValueError(f"--option {name} {setting}: {name} is not among the methods run")
            options.setdefault(name, []).append(setting)
        factories = {
            name: functools.partial(make_method, name, **method_arguments(name, options.get(name, ())))
            for name in config.methods
        }
    except ValueError as error:
        arguments.error(str(error))
    return config, factories


def main(argv: list[str] | None = None) -> int:
    arguments = parser()
    args = arguments.parse_args(argv)
    made: list[Path] = []  # the folders of --out made here: taken away again if nothing is written
    json_path = None
    with stop_on_signals() as requested:
        try:
            with requested.raising(Interrupted):  # a stop ends the run at once, its workers with it
                config, factories = configure(arguments, args)
                try:
                    made = made_folder(args.out)
                except ValueError as error:
                    arguments.error(f"--out {args.out}: {error}")

                from hdb_collab.evaluation.figures import write_figures
                from hdb_collab.evaluation.report import markdown_summary, write_results

                start = time.perf_counter()
                results = evaluate(config, factories, jobs=args.jobs)
                elapsed = time.perf_counter() - start
            json_path, _ = write_results(results, args.out)  # results.json and results.csv: a stop waits
            with requested.raising(Interrupted):
                figures = write_figures(results, args.out)
        except Interrupted as stop:
            if json_path is None:
                remove_empty(made)
                previous = args.out / "results.json"
                kept = f"; the previous {previous} is left as it was" if previous.exists() else ""
                print(f"hdb_evaluate: evaluation interrupted by {stop.name}: nothing written{kept}", file=sys.stderr)
            else:
                print(
                    f"hdb_evaluate: interrupted by {stop.name} while drawing the figures: {json_path} and "
                    "results.csv are written, the figures may be missing",
                    file=sys.stderr,
                )
            return stop.exit_code
        except OSError as error:
            written = "nothing written" if json_path is None else f"{json_path} and results.csv are written"
            print(f"hdb_evaluate: cannot write in {args.out}: {error}; {written}", file=sys.stderr)
            return 1
    print(markdown_summary(results))
    print(f"{len(results.runs)} runs in {elapsed:.0f} s -> {json_path}, results.csv and {len(figures)} figures")
    return 0
