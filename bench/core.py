"""Benchmark of the core: building the GShape:JShape database, recognition updates and answers.

- Build: the default database from six GShape:JShape demonstrations (``recorded`` timing).
- Updates: ``observe`` of one human state plus ``recognise`` (hierarchical search, future path and
  timed robot path), streamed over the left-out demonstration, for windows 1..16 with the DP
  solver and for small windows with the exhaustive one (``K^n`` sequences per level); every
  update's search is compared between the two (``identical``). In the hierarchical search K per
  level is small (2-8 nodes once the top level is pruned), so enumeration is cheap there; the
  ``flat`` rows search the deepest level alone with all of its nodes considered (``start_level`` =
  depth), where it is not. Python-level and C-level calls per update are counted with
  ``sys.setprofile``.
- Answers: ``runner.answer`` (predict + DMP synthesis from the robot's state) of ``hdb``,
  ``hdb_track`` and ``ip``, side by side on the same fold, after 10, 50 and 90 % of the left-out
  human demonstration was observed (warm: the median of repeated answers; the first one too), and
  ``streamed``: one answer after every observed state of the whole demonstration, as live, where
  paths of a new length miss the DMP regression cache (medians within 5 % of each fraction).

Writes ``bench/results/core.json``. Not a test: the figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from output import RESULTS, machine, timing_ms, write_json

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, Recogniser, RecognitionConfig
from hdb_collab.core.methods import make_method
from hdb_collab.core.recognition import hierarchical_search
from hdb_collab.datasets import load_pair
from hdb_collab.evaluation.runner import answer


def time_updates(db: HierarchicalDatabase, states: np.ndarray, config: RecognitionConfig, limit: int) -> np.ndarray:
    recogniser = Recogniser(db, config)
    for state in states[: config.window]:
        recogniser.observe(state)
    stream = states[config.window :][:limit]
    seconds = np.empty(stream.shape[0])
    for i, state in enumerate(stream):
        start = time.perf_counter()
        recogniser.observe(state)
        recogniser.recognise()
        seconds[i] = time.perf_counter() - start
    return seconds


def calls_per_update(db: HierarchicalDatabase, states: np.ndarray, config: RecognitionConfig, count: int = 100) -> dict:
    """Python function calls and C calls (numpy's included) of ``observe`` + ``recognise``."""
    recogniser = Recogniser(db, config)
    for state in states[: config.window]:
        recogniser.observe(state)
    counts: Counter[str] = Counter()

    def profile(frame, event, arg) -> None:
        if event in ("call", "c_call"):
            counts[event] += 1

    sys.setprofile(profile)
    try:
        for state in states[config.window : config.window + count]:
            recogniser.observe(state)
            recogniser.recognise()
    finally:
        sys.setprofile(None)
    return {"python_calls": counts["call"] / count, "c_calls": counts["c_call"] / count}


def identical_searches(db: HierarchicalDatabase, states: np.ndarray, window: int, start_level: int, limit: int) -> bool:
    """Both solvers give the same steps (levels, sequences, costs bit for bit, kept nodes) on the stream."""
    configs = [RecognitionConfig(window=window, solver=s, start_level=start_level) for s in ("dp", "exhaustive")]
    scaled = db.scaler.transform(states)
    for end in range(window, min(states.shape[0], window + limit)):
        steps = [hierarchical_search(db, scaled[end - window : end], config) for config in configs]
        if len(steps[0]) != len(steps[1]):
            return False
        for a, b in zip(*steps, strict=True):
            if not (
                a.level == b.level
                and a.cost == b.cost
                and np.array_equal(a.sequence, b.sequence)
                and np.array_equal(a.kept, b.kept)
            ):
                return False
    return True


def answers(training, test, fractions, repeats: int) -> dict:
    """Median wall time of ``answer`` (predict + synthesise) per method and observed fraction."""
    out = {}
    for name in ("hdb", "hdb_track", "ip"):
        method = make_method(name).fit(training)
        out[name] = {}
        for fraction in fractions:
            observed = max(2, int(round(fraction * len(test))))
            method.reset()
            observe = []
            for state in test.human[:observed]:
                start = time.perf_counter()
                method.observe(state)
                observe.append(time.perf_counter() - start)
            robot_state = test.robot[observed - 1]
            seconds, predict = [], []
            for _ in range(repeats):
                seconds.append(answer(method, robot_state, test.period)[1])
                start = time.perf_counter()
                method.predict(robot_state)
                predict.append(time.perf_counter() - start)
            out[name][f"{round(fraction * 100)}%"] = {
                "answer_median_ms": float(np.median(seconds) * 1e3),
                "answer_first_ms": float(seconds[0] * 1e3),
                "answer_p99_ms": float(np.percentile(seconds, 99) * 1e3),
                "predict_median_ms": float(np.median(predict) * 1e3),
                "observe_median_ms": float(np.median(observe) * 1e3),
            }
    return out


def streamed_answers(training, test, fractions) -> dict:
    """``answer`` after every observed state; medians around each fraction and over the stream."""
    out = {}
    for name in ("hdb", "hdb_track", "ip"):
        method = make_method(name).fit(training)
        method.reset()
        seconds = np.full(len(test), np.nan)
        for i, state in enumerate(test.human):
            method.observe(state)
            if i >= 4:
                seconds[i] = answer(method, test.robot[i], test.period)[1]
        out[name] = {
            "median_ms": float(np.nanmedian(seconds) * 1e3),
            "p99_ms": float(np.nanpercentile(seconds, 99) * 1e3),
        }
        for fraction in fractions:
            band = seconds[int((fraction - 0.05) * len(test)) : int((fraction + 0.05) * len(test))]
            out[name][f"{round(fraction * 100)}%_median_ms"] = float(np.nanmedian(band) * 1e3)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", default="GShape:JShape")
    parser.add_argument("--builds", type=int, default=5)
    parser.add_argument("--windows", type=int, nargs="+", default=list(range(1, 17)))
    parser.add_argument("--exhaustive-windows", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    parser.add_argument("--flat-updates", type=int, default=40)
    parser.add_argument("--passes", type=int, default=3, help="streams of the demonstration per update figure")
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--out", type=Path, default=RESULTS / "core.json")
    args = parser.parse_args(argv)

    demos = load_pair(args.pair)
    training, test = demos[:6], demos[6]
    build_seconds = []
    for _ in range(args.builds):
        start = time.perf_counter()
        db = HierarchicalDatabase(DatabaseConfig()).fit(training)
        build_seconds.append(time.perf_counter() - start)
    results: dict = {
        "pair": args.pair,
        "timing": "recorded",
        "samples": db.n_samples,
        "levels": db.depth,
        "nodes_per_level": [level.size for level in db.levels],
        "build_seconds_median": float(np.median(build_seconds)),
        "build_seconds_all": build_seconds,
        "machine": machine(),
    }

    hierarchical: dict = {"dp": {}, "exhaustive": {}, "identical": {}, "calls": {}, "passes": args.passes}
    # Every configuration streams the demonstration once per pass, the configurations interleaved:
    # a burst of load from elsewhere on the machine is shared out instead of landing on one of them.
    configs = [("dp", w, RecognitionConfig(window=w)) for w in args.windows] + [
        ("exhaustive", w, RecognitionConfig(window=w, solver="exhaustive")) for w in args.exhaustive_windows
    ]
    seconds: dict = {(solver, window): [] for solver, window, _ in configs}
    for _ in range(args.passes):
        for solver, window, config in configs:
            seconds[solver, window].append(time_updates(db, test.human, config, limit=len(test)))
    for (solver, window), runs in seconds.items():
        hierarchical[solver][window] = timing_ms(np.concatenate(runs))
    for window in args.windows:
        print(f"hierarchical dp window {window}: {hierarchical['dp'][window]['median_ms']:.3f} ms median")
    for window in args.exhaustive_windows:
        hierarchical["identical"][window] = identical_searches(db, test.human, window, 3, limit=len(test))
    for window in (4, 16):
        hierarchical["calls"][window] = calls_per_update(db, test.human, RecognitionConfig(window=window))
    results["hierarchical"] = hierarchical
    dp = hierarchical["dp"]
    results["ratios"] = {
        "hierarchical_exhaustive_over_dp_window_4": hierarchical["exhaustive"][4]["median_ms"] / dp[4]["median_ms"]
        if 4 in hierarchical["exhaustive"] and 4 in dp
        else None,
        "dp_window_16_over_window_4": dp[16]["median_ms"] / dp[4]["median_ms"] if 16 in dp and 4 in dp else None,
    }

    # The deepest level alone, all of its nodes considered: enumeration costs K^n.
    flat: dict = {"considered_nodes": db.levels[-1].size, "dp": {}, "exhaustive": {}}
    for window in (1, 2, 4, 8, 16):
        config = RecognitionConfig(window=window, start_level=db.depth)
        flat["dp"][window] = timing_ms(time_updates(db, test.human, config, limit=len(test)))
    config = RecognitionConfig(window=4, start_level=db.depth, solver="exhaustive")
    flat["exhaustive"][4] = timing_ms(time_updates(db, test.human, config, limit=args.flat_updates))
    flat["identical_window_4"] = identical_searches(db, test.human, 4, db.depth, limit=args.flat_updates)
    results["flat"] = flat
    results["ratios"]["flat_exhaustive_over_dp_window_4"] = (
        flat["exhaustive"][4]["median_ms"] / flat["dp"][4]["median_ms"]
    )
    ratio = results["ratios"]["flat_exhaustive_over_dp_window_4"]
    print(f"flat level ({flat['considered_nodes']} nodes), window 4: exhaustive/dp {ratio:.0f}")

    results["answers"] = answers(training, test, (0.1, 0.5, 0.9), args.repeats)
    for name, by_fraction in results["answers"].items():
        results["ratios"][f"{name}_answer_90_over_10"] = (
            by_fraction["90%"]["answer_median_ms"] / by_fraction["10%"]["answer_median_ms"]
        )
    ip50 = results["answers"]["ip"]["50%"]["answer_median_ms"]
    for name in ("hdb", "hdb_track"):
        results["ratios"][f"ip_over_{name}_answer_50"] = ip50 / results["answers"][name]["50%"]["answer_median_ms"]
    results["streamed_answers"] = streamed = streamed_answers(training, test, (0.1, 0.5, 0.9))
    for name, figures in streamed.items():
        results["ratios"][f"{name}_streamed_90_over_10"] = figures["90%_median_ms"] / figures["10%_median_ms"]
    for name in ("hdb", "hdb_track"):
        results["ratios"][f"ip_over_{name}_streamed_50"] = (
            streamed["ip"]["50%_median_ms"] / streamed[name]["50%_median_ms"]
        )
    write_json(args.out, results)
    print(json.dumps({key: results[key] for key in ("ratios", "answers", "streamed_answers")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
