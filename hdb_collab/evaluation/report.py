"""Writing results: results.json, results.csv, and the markdown tables the README and docs/ show."""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
from pathlib import Path

import numpy as np

from hdb_collab.core import strict_json
from hdb_collab.core.atomic import write_text_atomically
from hdb_collab.evaluation.runner import Results
from hdb_collab.evaluation.significance import SIGNIFICANCE, chance_lower_on, sign_flip_p_value

RUN_FIELDS = ("pair", "fold", "condition", "method", "mse", "seconds")
MULTI_FIELDS = ("task_true", "task_recognised", "mse_oracle")


def write_results(results: Results, out: Path) -> tuple[Path, Path]:
    """results.json (``Results.to_json``, as strict JSON) and results.csv (one row per run) in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = out / "results.json", out / "results.csv"
    write_text_atomically(json_path, strict_json.dumps(results.to_json(), indent=1))
    table = io.StringIO(newline="")
    fields = RUN_FIELDS + (MULTI_FIELDS if results.config.multi else ())
    writer = csv.DictWriter(table, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    writer.writerows(results.runs)
    write_text_atomically(csv_path, table.getvalue())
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
    if results.config.multi:
        for key, label, scale in (
            ("task_accuracy", "task accuracy %", 100.0),
            ("mse_oracle_mean", "oracle-db MSE", 1.0),
        ):
            lines += [
                f"| {m} {label} | " + " | ".join(f"{summary[m][str(c)][key] * scale:.2f}" for c in conditions) + " |"
                for m in results.config.methods
            ]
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
    """Per pair and condition, mean MSE over the folds of ``first`` / ``second``; the better one in bold.

    Closing rows count the pairs on which each is lower, and those on which it is lower beyond the
    folds' noise (paired sign-flip test, p < ``SIGNIFICANCE``), and give the same test's p-value
    over all folds of all pairs (what the mean MSE compares).
    """
    _check_methods(results, first, second)
    conditions = results.config.conditions
    lines = [
        f"| pair ({first} / {second}) | " + " | ".join(f"{c:g} %" for c in conditions) + " |",
        "|---|" + "---|" * len(conditions),
    ]
    lower = np.zeros((len(conditions), 2), dtype=int)
    beyond_noise = np.zeros((len(conditions), 2), dtype=int)
    pooled: list[list[np.ndarray]] = [[] for _ in conditions]  # per condition, each pair's differences
    for pair in results.config.pairs:
        cells = []
        for i, c in enumerate(conditions):
            a, b = (_fold_errors(results, pair, c, m) for m in (first, second))
            better = int(not a.mean() < b.mean())  # 0: first, 1: second
            lower[i, better] += 1
            beyond_noise[i, better] += sign_flip_p_value(a - b) < SIGNIFICANCE
            pooled[i].append(a - b)
            cells.append(
                f"**{a.mean():.1f}** / {b.mean():.1f}" if better == 0 else f"{a.mean():.1f} / **{b.mean():.1f}**"
            )
        lines.append(f"| {pair} | " + " | ".join(cells) + " |")
    lines.append("| pairs lower | " + " | ".join(f"{x} / {y}" for x, y in lower) + " |")
    lines.append(f"| of them p < {SIGNIFICANCE:g} | " + " | ".join(f"{x} / {y}" for x, y in beyond_noise) + " |")
    lines.append("| all folds, p | " + " | ".join(f"{sign_flip_p_value(np.concatenate(d)):.2g}" for d in pooled) + " |")
    return "\n".join(lines)


TARGET_MARGINS = (0.0, 0.02, 0.05, 0.1, 0.2)  # fractions of the second method's MSE on a pair


def markdown_pairs_target(results: Results, first: str, second: str, at_least: int) -> str:
    """How likely ``first`` would be lower than ``second`` on at least ``at_least`` pairs, per condition,
    were it better on every pair by a share of ``second``'s MSE there, its folds as noisy as measured.

    What a per-pair target asks of a method: the first row (no margin) is the chance of an equal
    method meeting it; the measured count of pairs lower is the last row.
    """
    _check_methods(results, first, second)
    conditions, pairs = results.config.conditions, results.config.pairs
    errors = {c: [[_fold_errors(results, p, c, m) for m in (first, second)] for p in pairs] for c in conditions}
    lines = [
        f"| {first} better than {second} on every pair by | " + " | ".join(f"{c:g} %" for c in conditions) + " |",
        "|---|" + "---|" * len(conditions),
    ]
    for share in TARGET_MARGINS:
        cells = []
        for c in conditions:
            differences = [a - b for a, b in errors[c]]
            margins = [share * b.mean() for _, b in errors[c]]
            cells.append(f"{chance_lower_on(differences, margins, at_least):.2f}")
        label = f"{share:.0%} of {second}'s MSE: chance of >= {at_least} of {len(pairs)} pairs lower"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    measured = [sum(a.mean() < b.mean() for a, b in errors[c]) for c in conditions]
    lines.append("| measured: pairs lower | " + " | ".join(str(n) for n in measured) + " |")
    return "\n".join(lines)


def _not_run(results: Results, *methods: str) -> str | None:
    """Why ``results`` cannot compare ``methods``: the first of them it lacks, and what it holds; None if it can."""
    missing = [m for m in methods if m not in results.config.methods]
    if not missing:
        return None
    return f"method {missing[0]!r} was not run; the results hold {', '.join(results.config.methods)}"


def _check_methods(results: Results, *methods: str) -> None:
    if (reason := _not_run(results, *methods)) is not None:
        raise ValueError(reason)


def _fold_errors(results: Results, pair: str, condition: float, method: str) -> np.ndarray:
    """A method's MSE per fold ``(F,)`` on one pair at one condition, in fold order."""
    runs = sorted(
        (r["fold"], r["mse"])
        for r in results.runs
        if r["pair"] == pair and r["condition"] == condition and r["method"] == method
    )
    return np.array([mse for _, mse in runs])


_BLOCK = re.compile(r"(<!-- results: (?P<args>[^>]*?) -->\n)(?P<body>.*?)(<!-- /results -->)", re.DOTALL)


class ResultsFileError(ValueError):
    """A results.json that cannot be read: missing, not JSON, or not what ``hdb_evaluate`` writes."""


def read_results(path: Path) -> Results:
    """The results of a results.json file; ``ResultsFileError`` naming it if it cannot be read."""
    try:
        text = path.read_text()
    except OSError as error:
        raise ResultsFileError(f"{path}: cannot read it: {error.strerror or error}") from error
    try:
        document = json.loads(text)  # from_json turns the strings of non-finite numbers back
    except ValueError as error:  # JSONDecodeError, or bytes that are not UTF-8
        raise ResultsFileError(f"{path}: not JSON ({error})") from error
    try:
        return Results.from_json(document)
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise ResultsFileError(f"{path}: not a results.json of hdb_evaluate ({error!r})") from error


def _block_tables(args: str, root: Path) -> str:
    """The tables a README block asks for: ``PATH`` (the summary), ``PATH per-pair FIRST SECOND`` or
    ``PATH pairs-target FIRST SECOND AT_LEAST``."""
    path, *rest = args.split()
    results = read_results(root / path)
    if not rest:
        return markdown_summary(results)
    if rest[0] == "per-pair" and len(rest) == 3:
        return markdown_per_pair(results, rest[1], rest[2])
    if rest[0] == "pairs-target" and len(rest) == 4 and rest[3].isdigit():
        return markdown_pairs_target(results, rest[1], rest[2], int(rest[3]))
    raise ValueError(
        f"README block 'results: {args}': expected 'PATH', 'PATH per-pair FIRST SECOND' "
        "or 'PATH pairs-target FIRST SECOND AT_LEAST'"
    )


def render_readme(text: str, root: Path) -> str:
    """``text`` with every ``<!-- results: ... -->`` block refilled from the results.json it names.

    The README's result tables are generated, never typed: a copied table drifts from its file.
    """
    return _BLOCK.sub(lambda m: f"{m.group(1)}{_block_tables(m.group('args'), root)}\n{m.group(4)}", text)


def main(argv: list[str] | None = None) -> int:
    """Print the README tables of one or more results.json files, or refill the blocks of documents."""
    parser = argparse.ArgumentParser(prog="python -m hdb_collab.evaluation.report", description=main.__doc__)
    parser.add_argument("results", nargs="*", type=Path)
    parser.add_argument(
        "--per-pair",
        nargs=2,
        metavar=("FIRST", "SECOND"),
        help="also compare two methods per pair (a file lacking one of them: its summary only)",
    )
    parser.add_argument(
        "--pairs-target",
        type=int,
        metavar="AT_LEAST",
        help="with --per-pair: the chance of being lower on at least this many pairs, if better by a margin",
    )
    parser.add_argument(
        "--readme",
        type=Path,
        nargs="+",
        default=[],
        metavar="DOCUMENT",
        help="refill these documents' '<!-- results: ... -->' blocks in place (paths relative to each document)",
    )
    args = parser.parse_args(argv)
    if not args.results and not args.readme:
        parser.error("give one or more results.json files, or --readme DOCUMENT ...")
    if args.pairs_target is not None and not args.per_pair:
        parser.error("--pairs-target compares the two methods of --per-pair: give --per-pair FIRST SECOND")
    for document in args.readme:
        try:
            text = document.read_text()
            rendered = render_readme(text, document.parent)
            if rendered != text:
                write_text_atomically(document, rendered)
        except OSError as error:
            parser.error(f"{document}: {error.strerror or error}")
        except ValueError as error:  # a block malformed, or naming a results file that cannot be read
            parser.error(f"{document}: {error}")
        print(f"{document}: {'refilled' if rendered != text else 'already current'}")
    documents = []
    for path in args.results:
        try:
            documents.append((path, read_results(path)))
        except ResultsFileError as error:
            parser.error(str(error))
    compare = " ".join(args.per_pair or ())
    if args.per_pair and documents and all(_not_run(results, *args.per_pair) for _, results in documents):
        held = "; ".join(f"{path} holds {', '.join(results.config.methods)}" for path, results in documents)
        parser.error(f"--per-pair {compare}: no results file holds both methods ({held})")
    for path, results in documents:
        print(f"### {path} ({results.config.protocol} protocol, {results.config.timing} timing)\n")
        print(markdown_summary(results) + "\n")
        if not args.per_pair:
            continue
        if (reason := _not_run(results, *args.per_pair)) is not None:  # a run of other methods: its summary only
            print(f"--per-pair {compare} left out for {path}: {reason}\n")
            continue
        print(markdown_per_pair(results, *args.per_pair) + "\n")
        if args.pairs_target is not None:
            print(markdown_pairs_target(results, *args.per_pair, args.pairs_target) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
