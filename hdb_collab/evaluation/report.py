"""Writing results: results.json, results.csv, and the markdown tables the README shows."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from hdb_collab.evaluation.runner import Results

RUN_FIELDS = ("pair", "fold", "condition", "method", "mse", "seconds")


def _write_atomically(path: Path, text: str) -> None:
    """Temporary file in the same folder, flushed, then renamed: never a half-written result."""
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", delete=False) as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(handle.name, path)


def write_results(results: Results, out: Path) -> tuple[Path, Path]:
    """results.json (the whole document) and results.csv (one row per run) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = out / "results.json", out / "results.csv"
    _write_atomically(json_path, json.dumps(results.to_json(), indent=1) + "\n")
    with tempfile.NamedTemporaryFile("w", dir=out, prefix=".results.csv.", delete=False, newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=RUN_FIELDS)
        writer.writeheader()
        writer.writerows(results.runs)
    os.replace(handle.name, csv_path)
    return json_path, csv_path


def markdown_summary(results: Results) -> str:
    """Mean MSE over all pairs and folds, and median milliseconds per answer, per condition and method."""
    summary = results.summary()
    conditions = results.config.conditions
    header = "| method | " + " | ".join(f"{c:g} %" for c in conditions) + " |"
    rule = "|---|" + "---|" * len(conditions)
    mse = [
        f"| {m} MSE | " + " | ".join(f"{summary[m][str(c)]['mse_mean']:.2f}" for c in conditions) + " |"
        for m in results.config.methods
    ]
    ms = [
        f"| {m} ms | " + " | ".join(f"{summary[m][str(c)]['seconds_median'] * 1e3:.2f}" for c in conditions) + " |"
        for m in results.config.methods
    ]
    lines = [header, rule, *mse, *ms]
    if results.executed:
        lines += ["", "| method | executed_mse | executed_tmse |", "|---|---|---|"]
        for method in results.config.methods:
            rows = [e for e in results.executed if e["method"] == method]
            lines.append(
                f"| {method} | {np.mean([e['executed_mse'] for e in rows]):.2f} | "
                f"{np.mean([e['executed_tmse'] for e in rows]):.2f} |"
            )
    return "\n".join(lines)
