"""Writing results: results.json, results.csv, and the markdown tables the README shows."""

from __future__ import annotations

import argparse
import csv
import io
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
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(handle.name, 0o666 & ~umask)  # a temporary file is private; a result is not
    os.replace(handle.name, path)


def write_results(results: Results, out: Path) -> tuple[Path, Path]:
    """results.json (the whole document) and results.csv (one row per run) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = out / "results.json", out / "results.csv"
    _write_atomically(json_path, json.dumps(results.to_json(), indent=1) + "\n")
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=RUN_FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(results.runs)
    _write_atomically(csv_path, table.getvalue())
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


def markdown_per_pair(results: Results, first: str, second: str) -> str:
    """Per pair and condition, mean MSE over the folds of ``first`` / ``second``; the better one in bold."""
    conditions = results.config.conditions
    lines = [
        f"| pair ({first} / {second}) | " + " | ".join(f"{c:g} %" for c in conditions) + " |",
        "|---|" + "---|" * len(conditions),
    ]
    for pair in results.config.pairs:
        cells = []
        for c in conditions:
            a, b = (
                np.mean(
                    [r["mse"] for r in results.runs if r["pair"] == pair and r["condition"] == c and r["method"] == m]
                )
                for m in (first, second)
            )
            cells.append(f"**{a:.1f}** / {b:.1f}" if a < b else f"{a:.1f} / **{b:.1f}**")
        lines.append(f"| {pair} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the README tables of one or more results.json files."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("results", nargs="+", type=Path)
    parser.add_argument("--per-pair", nargs=2, metavar=("FIRST", "SECOND"), help="also compare two methods per pair")
    args = parser.parse_args(argv)
    for path in args.results:
        results = Results.from_json(json.loads(path.read_text()))
        print(f"### {path} ({results.config.protocol} protocol, {results.config.timing} timing)\n")
        print(markdown_summary(results) + "\n")
        if args.per_pair:
            print(markdown_per_pair(results, *args.per_pair) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
