"""Figures like the paper's Fig. 4 (one pair), Fig. 5 (MSE over all pairs) and Fig. 6 (time)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - the backend is chosen first
import numpy as np  # noqa: E402

from hdb_collab.core.atomic import write_atomically  # noqa: E402
from hdb_collab.datasets import load_pair  # noqa: E402
from hdb_collab.evaluation.runner import Results  # noqa: E402


def _errorbars(ax, results: Results, runs: list[dict], conditions, over: str) -> None:
    """MSE mean +- std per condition for each method, methods side by side.

    ``over="folds"``: std over the runs given; ``over="pairs"``: std over the per-pair means.
    """
    methods = results.config.methods
    offsets = np.linspace(-0.6, 0.6, len(methods)) if len(methods) > 1 else [0.0]
    for offset, method in zip(offsets, methods, strict=True):
        values = []
        for c in conditions:
            chosen = [r for r in runs if r["method"] == method and r["condition"] == c]
            if over == "pairs":
                pairs = sorted({r["pair"] for r in chosen})
                values.append(np.array([np.mean([r["mse"] for r in chosen if r["pair"] == p]) for p in pairs]))
            else:
                values.append(np.array([r["mse"] for r in chosen]))
        ax.errorbar(
            np.array(conditions, dtype=float) + offset,
            [v.mean() for v in values],
            yerr=[v.std() for v in values],
            marker="o",
            ms=4,
            capsize=3,
            label=method,
        )
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("observed [%]")
    ax.set_ylabel(f"MSE (arc length), mean +- std over {over}")
    ax.grid(alpha=0.3)
    ax.legend()


def figure_pair(results: Results, pair: str, path: Path) -> Path:
    """Fig. 4: the pair's human set, robot set, and MSE per condition over its folds.

    A 3-D human is drawn in 3-D; more than two joints are drawn over normalised time.
    """
    demos = load_pair(pair, results.config.timing)
    figure = plt.figure(figsize=(15, 4.5))
    human_3d = len(demos[0].human_axes) == 3
    human_ax = figure.add_subplot(1, 3, 1, **({"projection": "3d"} if human_3d else {}))
    robot_ax = figure.add_subplot(1, 3, 2)
    joints_over_time = len(demos[0].joint_names) > 2
    for demo in demos:
        human_ax.plot(*demo.human_positions.T, lw=1)
        if joints_over_time:
            phase = np.linspace(0.0, 1.0, len(demo))
            for j in range(len(demo.joint_names)):
                robot_ax.plot(phase, demo.robot_positions[:, j], lw=0.8, color=f"C{j}")
        else:
            robot_ax.plot(*demo.robot_positions.T, lw=1)
    human_ax.set_title("human demonstrations")
    robot_ax.set_title("robot demonstrations")
    for label, axis in zip(demos[0].human_axes, ("x", "y", "z"), strict=False):
        getattr(human_ax, f"set_{axis}label")(label)
    if joints_over_time:
        robot_ax.set_xlabel("normalised time")
        robot_ax.set_ylabel("joint positions (one colour per joint)")
    else:
        robot_ax.set_xlabel(demos[0].joint_names[0])
        robot_ax.set_ylabel(demos[0].joint_names[1])
        robot_ax.plot(0, 0, "k.", ms=8)
        robot_ax.set_aspect("equal", adjustable="datalim")
    if not human_3d:
        human_ax.plot(0, 0, "k.", ms=8)
        human_ax.set_aspect("equal", adjustable="datalim")
    mse_ax = figure.add_subplot(1, 3, 3)
    _errorbars(mse_ax, results, [r for r in results.runs if r["pair"] == pair], results.config.conditions, "folds")
    mse_ax.set_title(f"MSE over {len(demos)} folds")
    figure.suptitle(f"{pair} ({results.config.protocol} protocol, {results.config.timing} timing)")
    return save_figure(figure, path)


def figure_mse(results: Results, path: Path) -> Path:
    """Fig. 5: MSE mean +- std over the pairs' means; the right panel without the first two conditions."""
    conditions = results.config.conditions
    figure, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    _errorbars(axes[0], results, results.runs, conditions, "pairs")
    axes[0].set_title("all conditions")
    _errorbars(axes[1], results, results.runs, conditions[2:], "pairs")
    axes[1].set_title("without the first two conditions")
    figure.suptitle(
        f"{len(results.config.pairs)} pairs ({results.config.protocol} protocol, {results.config.timing} timing)"
    )
    return save_figure(figure, path)


def figure_time(results: Results, path: Path) -> Path:
    """Fig. 6: calculation time per answer (predict + synthesise), median and 25-75 % band."""
    conditions = np.array(results.config.conditions, dtype=float)
    figure, ax = plt.subplots(figsize=(6.5, 4.5))
    for method in results.config.methods:
        seconds = [results.values(method, c, "seconds") * 1e3 for c in results.config.conditions]
        ax.plot(conditions, [np.median(s) for s in seconds], marker="o", ms=4, label=method)
        ax.fill_between(
            conditions, [np.percentile(s, 25) for s in seconds], [np.percentile(s, 75) for s in seconds], alpha=0.2
        )
    ax.set_yscale("log")
    ax.set_xlabel("observed [%]")
    ax.set_ylabel("time per answer [ms]")
    ax.set_title(f"calculation time ({results.config.protocol}, {results.config.timing})")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return save_figure(figure, path)


def figure_task_accuracy(results: Results, path: Path) -> Path:
    """Multi-task mode: how often each method recognised the left-out demonstration's task."""
    conditions = np.array(results.config.conditions, dtype=float)
    summary = results.summary()
    figure, ax = plt.subplots(figsize=(6.5, 4.5))
    for method in results.config.methods:
        accuracy = [summary[method][str(c)]["task_accuracy"] * 100 for c in results.config.conditions]
        ax.plot(conditions, accuracy, marker="o", ms=4, label=method)
    ax.axhline(100.0 / len(results.config.pairs), color="0.6", ls=":", label="chance")
    ax.set_ylim(0, 102)
    ax.set_xlabel("observed [%]")
    ax.set_ylabel("task recognised [%]")
    ax.set_title(f"{len(results.config.pairs)} tasks in one database ({results.config.protocol})")
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(figure, path)


def figure_confusion(results: Results, path: Path, condition: float | None = None) -> Path:
    """Multi-task mode: confusion matrices (true task by row) at ``condition`` (default: nearest 10 %)."""
    conditions = results.config.conditions
    condition = min(conditions, key=lambda c: abs(c - 10)) if condition is None else condition
    tasks = list(results.config.pairs)
    methods = results.config.methods
    figure, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 4.4), squeeze=False)
    for ax, method in zip(axes[0], methods, strict=True):
        counts = np.zeros((len(tasks), len(tasks) + 1))
        for run in results.runs:
            if run["method"] == method and run["condition"] == condition:
                recognised = run["task_recognised"]
                column = tasks.index(recognised) if recognised in tasks else len(tasks)
                counts[tasks.index(run["task_true"]), column] += 1
        ax.imshow(counts / np.maximum(counts.sum(axis=1, keepdims=True), 1), cmap="Blues", vmin=0, vmax=1)
        ax.set_xticks(range(len(tasks) + 1), [*range(1, len(tasks) + 1), "-"], fontsize=7)
        ax.set_yticks(range(len(tasks)), [f"{i + 1} {t}" for i, t in enumerate(tasks)], fontsize=6)
        accuracy = np.trace(counts[:, : len(tasks)]) / max(counts.sum(), 1)
        ax.set_title(f"{method}: {accuracy:.0%}", fontsize=9)
        ax.set_xlabel("recognised task (- none)", fontsize=8)
    figure.suptitle(f"task confusion at {condition:g} % observed")
    return save_figure(figure, path)


def save_figure(figure, path: Path, dpi: int = 100) -> Path:
    """Lay ``figure`` out, write it to ``path`` atomically (its format from the suffix) and close it."""
    figure.tight_layout()
    write_atomically(path, lambda handle: figure.savefig(handle, format=path.suffix.lstrip("."), dpi=dpi))
    plt.close(figure)
    return path


def write_figures(results: Results, out: Path) -> list[Path]:
    """fig4_<H>-<R>.png for every pair, fig5_mse.png and fig6_time.png in ``out``; in multi-task mode
    also fig7_task_accuracy.png and fig8_confusion.png."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [figure_pair(results, pair, out / f"fig4_{pair.replace(':', '-')}.png") for pair in results.config.pairs]
    paths += [figure_mse(results, out / "fig5_mse.png"), figure_time(results, out / "fig6_time.png")]
    if results.config.multi:
        paths += [
            figure_task_accuracy(results, out / "fig7_task_accuracy.png"),
            figure_confusion(results, out / "fig8_confusion.png"),
        ]
    return paths
