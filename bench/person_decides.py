"""Tables and figures of the benchmarks where the person decides (coupled LASA pairs, 3-D handovers).

Reads the runner's results.json of every run and the goal errors (``hdb_collab.evaluation.goals``)
from ``--results`` (the layout the commands of docs/HDB_TRACK.md write), writes compact summaries (no per-run
records: those are reproduced by the commands), figures and ``tables.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend is chosen first
import numpy as np  # noqa: E402

from hdb_collab.core import strict_json  # noqa: E402
from hdb_collab.core.atomic import write_text_atomically  # noqa: E402
from hdb_collab.evaluation.figures import save_figure  # noqa: E402
from hdb_collab.evaluation.significance import SIGNIFICANCE, sign_flip_p_value  # noqa: E402

PROTOCOLS = ("closed_loop", "paper")
TIMINGS = ("recorded", "samples")
RUNS = {"coupled": ("",), "handover": ("families_", "all_")}


def load(path: Path) -> dict:
    return strict_json.loads(path.read_text())


def pair_folds(doc: dict, key: str) -> dict[str, dict[str, np.ndarray]]:
    """Per method and pair, an executed measure per fold ``(F,)``, in fold order."""
    executed = sorted(doc["executed"], key=lambda e: e["fold"])
    return {
        m: {p: np.array([e[key] for e in executed if e["method"] == m and e["pair"] == p]) for p in doc["pairs"]}
        for m in doc["methods"]
    }


def pair_means(doc: dict, key: str) -> dict[str, dict[str, float]]:
    """Per method and pair, the mean over folds of an executed measure."""
    return {m: {p: float(folds.mean()) for p, folds in by_pair.items()} for m, by_pair in pair_folds(doc, key).items()}


def compact(doc: dict) -> dict:
    """What docs/HDB_TRACK.md quotes: summary, executed per fold, per-pair means per condition."""
    means = {
        m: {
            p: {
                str(c): float(
                    np.mean(
                        [r["mse"] for r in doc["runs"] if r["method"] == m and r["pair"] == p and r["condition"] == c]
                    )
                )
                for c in doc["conditions"]
            }
            for p in doc["pairs"]
        }
        for m in doc["methods"]
    }
    kept = {k: doc[k] for k in ("pairs", "conditions", "methods", "summary", "config", "protocol", "timing")}
    return {**kept, "pair_condition_means": means, "executed": doc.get("executed", [])}


def rounded(value: object) -> object:
    """Floats to 5 significant digits, all the way down (the summaries stay small)."""
    if isinstance(value, float):
        return float(f"{value:.5g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [rounded(v) for v in value]
    return value


def fmt(value: float) -> str:
    return f"{value:.3g}"


def executed_table(docs: dict[str, dict], methods: list[str]) -> str:
    """Closed loop: mean executed MSE (arc length) and time-aligned MSE per spec and method."""
    lines = ["| spec | timing | " + " | ".join(methods) + " |", "|---|---|" + "---|" * len(methods)]
    for (label, timing), doc in docs.items():
        mse, tmse = pair_means(doc, "executed_mse"), pair_means(doc, "executed_tmse")
        for pair in doc["pairs"]:
            best = min(mse[m][pair] for m in methods)
            cells = [
                (f"**{fmt(mse[m][pair])}**" if mse[m][pair] == best else fmt(mse[m][pair])) + f" / {fmt(tmse[m][pair])}"
                for m in methods
            ]
            lines.append(f"| {pair} | {timing} | " + " | ".join(cells) + " |")
        if len(doc["pairs"]) > 1:
            cells = [f"{fmt(np.mean(list(mse[m].values())))} / {fmt(np.mean(list(tmse[m].values())))}" for m in methods]
            lines.append(f"| mean of {label} | {timing} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def condition_table(doc: dict, methods: list[str]) -> str:
    """Mean answer MSE per condition over all runs (pairs x folds), three significant digits."""
    conditions = doc["conditions"]
    lines = ["| method | " + " | ".join(f"{c:g} %" for c in conditions) + " |", "|---|" + "---|" * len(conditions)]
    mse = {m: [doc["summary"][m][str(c)]["mse_mean"] for c in conditions] for m in methods}
    best = np.min(list(mse.values()), axis=0)
    for m in methods:
        cells = [f"**{fmt(v)}**" if v == b else fmt(v) for v, b in zip(mse[m], best, strict=True)]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def wins(doc: dict, key: str, methods: list[str]) -> str:
    """Per method: on how many pairs it beats its _no_human ablation, IP and the mean, and on how
    many of them, and of those it loses, the difference is beyond the folds' noise (sign-flip test)."""
    pairs = doc["pairs"]
    folds = pair_folds(doc, key)
    rows = []
    for m in methods:
        if m.endswith("_no_human") or m == "mean":
            continue
        cells = []
        for other in (f"{m}_no_human", "ip", "mean"):
            gaps = [folds[m][p] - folds[other][p] for p in pairs]
            sure = [sign_flip_p_value(g) < SIGNIFICANCE for g in gaps]
            won = sum(g.mean() < 0 for g in gaps)
            won_sure = sum(s and g.mean() < 0 for g, s in zip(gaps, sure, strict=True))
            lost_sure = sum(s and g.mean() >= 0 for g, s in zip(gaps, sure, strict=True))
            cells.append(f"{won}/{len(pairs)} ({won_sure} / {lost_sure})")
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    header = (
        f"| method ({key}; in brackets: pairs won / lost with p < {SIGNIFICANCE:g}) "
        "| beats its _no_human | beats ip | beats mean |"
    )
    return "\n".join([header, "|---|---|---|---|", *rows])


def goal_summary(rows: list[dict], scale: float, tolerance: float, unit: str) -> str:
    methods = list(dict.fromkeys(r["method"] for r in rows))
    specs = list(dict.fromkeys(r["spec"] for r in rows))
    keys = ("answer_error", "closed_error", "executed_error")
    lines = [
        f"| spec | method | answer at half the movement: median {unit}, share within {scale * tolerance:g} {unit} | "
        "closed loop, same instant | closed loop, executed end |",
        "|---|---|---|---|---|",
    ]
    groups = [(s, [s]) for s in specs] + ([("all specs", specs)] if len(specs) > 1 else [])
    for label, chosen in groups:
        for m in methods:
            picked = [r for r in rows if r["method"] == m and r["spec"] in chosen]
            cells = []
            for key in keys:
                values = np.array([r[key] for r in picked])
                cells.append(f"{scale * np.median(values):.2f}, {np.mean(values <= tolerance):.0%}")
            lines.append(f"| {label} | {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure_executed(docs: dict[str, dict], methods: list[str], path: Path, title: str) -> None:
    """Executed MSE per spec (or pair) and method: closed loop, recorded timing, mean and std over folds."""
    pairs = [p for doc in docs.values() for p in doc["pairs"]]
    figure, ax = plt.subplots(figsize=(max(8, 1.1 * len(pairs) + 3), 4.5))
    width = 0.8 / len(methods)
    for j, m in enumerate(methods):
        means, stds = [], []
        for doc in docs.values():
            for p in doc["pairs"]:
                values = [e["executed_mse"] for e in doc["executed"] if e["method"] == m and e["pair"] == p]
                means.append(np.mean(values))
                stds.append(np.std(values))
        ax.bar(
            np.arange(len(pairs)) + (j - (len(methods) - 1) / 2) * width, means, width, yerr=stds, label=m, capsize=2
        )
    ax.set_xticks(np.arange(len(pairs)), [p.replace("@coupled", "") for p in pairs], rotation=30, ha="right")
    ax.set_yscale("log")
    ax.set_ylabel("executed MSE (arc length), mean +- std over folds")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=4)
    ax.grid(alpha=0.3, axis="y")
    save_figure(figure, path)


def figure_goals(rows: list[dict], path: Path, scale: float, tolerance: float, unit: str, title: str) -> None:
    """Cumulative share of left-out demos by goal error, per method: at half the movement, and executed."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    figure, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for ax, key, label in zip(
        axes,
        ("answer_error", "executed_error"),
        ("answer at half the movement", "closed loop, executed end"),
        strict=True,
    ):
        for m in methods:
            values = np.sort([scale * r[key] for r in rows if r["method"] == m])
            ax.plot(values, np.arange(1, len(values) + 1) / len(values), label=m)
        ax.axvline(scale * tolerance, color="k", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel(f"goal error ({unit})")
        ax.set_title(label)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("share of left-out demonstrations")
    axes[1].legend(fontsize=7)
    figure.suptitle(title)
    save_figure(figure, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results"))
    parser.add_argument("--out", type=Path, default=Path("docs/person"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    tables = []
    for bench, prefixes in RUNS.items():
        docs = {}
        for prefix in prefixes:
            for protocol in PROTOCOLS:
                for timing in TIMINGS:
                    name = f"{prefix}{protocol}_{timing}"
                    folder = args.results / bench / name
                    doc = load(folder / "results.json")
                    target = args.out / f"{bench}_{name}"
                    target.mkdir(exist_ok=True)
                    write_text_atomically(target / "summary.json", strict_json.dumps(rounded(compact(doc))))
                    pair_figures = [p.name for p in folder.glob("fig4_handover*")] if timing == "recorded" else []
                    for figure in ("fig5_mse.png", "fig6_time.png", *pair_figures):
                        shutil.copy(folder / figure, target / figure)
                    if protocol == "closed_loop":
                        docs[(prefix.rstrip("_") or "pairs", timing)] = doc
                    tables.append(
                        f"### {bench} {name}: answer MSE per condition\n\n{condition_table(doc, doc['methods'])}"
                    )
        methods = next(iter(docs.values()))["methods"]
        tables.append(f"### {bench}: closed loop, executed MSE / time-aligned MSE\n\n{executed_table(docs, methods)}")
        for (label, timing), doc in docs.items():
            for key in ("executed_mse", "executed_tmse"):
                tables.append(f"### {bench} {label} {timing}: wins per pair\n\n{wins(doc, key, methods)}")
        recorded = {k: v for k, v in docs.items() if k[1] == "recorded"}
        figure_executed(recorded, methods, args.out / f"{bench}_executed.png", f"{bench}: closed loop, recorded timing")
    for bench, scale, tolerance, unit in (("handover", 100.0, 0.03, "cm"), ("coupled", 1.0, 1.0, "units")):
        rows = load(args.results / bench / "goals.json")["rows"]
        write_text_atomically(args.out / f"{bench}_goals.json", strict_json.dumps(rounded(rows)))
        tables.append(f"### {bench}: goal errors\n\n{goal_summary(rows, scale, tolerance, unit)}")
        figure_goals(rows, args.out / f"{bench}_goals.png", scale, tolerance, unit, f"{bench}: goal errors")
    write_text_atomically(args.out / "tables.md", "\n\n".join(tables) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
