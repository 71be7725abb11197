"""What the evaluation commands write and print for a user: strict JSON, per-pair tables of runs that
lack a method, and a ``--help`` that names every accepted ``--pairs`` form."""

import json
import math
import subprocess
from pathlib import Path

import pytest

from hdb_collab.datasets import PAIR_SETS
from hdb_collab.datasets.handover import FAMILIES
from hdb_collab.evaluation import EvaluationConfig, Results, cli, goals, report

PAIR = "GShape:JShape"


def made_results(methods, parameters=None) -> Results:
    """Results of two folds at one condition, made up: what the report reads, without a run."""
    config = EvaluationConfig(pairs=(PAIR,), conditions=(50,), methods=methods)
    runs = [
        {"pair": PAIR, "fold": fold, "condition": 50, "method": m, "mse": 1.0 + i + fold, "seconds": 0.01}
        for i, m in enumerate(methods)
        for fold in range(2)
    ]
    return Results(config, runs=runs, method_parameters=parameters or {m: {} for m in methods})


def strict_loads(text: str):
    """JSON as a strict parser (JavaScript's JSON.parse) reads it: no Infinity, -Infinity or NaN."""

    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_an_infinite_hyper_parameter_is_written_as_strict_json_and_read_back_equal(tmp_path):
    beams = {"task_beam": math.inf, "floor": -math.inf, "state_beam": 30.0}
    results = made_results(("hdb_track", "mean"), {"hdb_track": {"config": beams}, "mean": {}})
    json_path, _ = report.write_results(results, tmp_path)
    document = strict_loads(json_path.read_text())
    config = document["config"]["method_parameters"]["hdb_track"]["config"]
    assert config == {"task_beam": "Infinity", "floor": "-Infinity", "state_beam": 30.0}
    assert report.read_results(json_path) == results
    older = tmp_path / "older.json"  # as hdb_evaluate wrote it before (docs/*/results.json): bare Infinity
    parameters = dict(document["config"], method_parameters=results.method_parameters)
    older.write_text(json.dumps(dict(document, config=parameters), indent=1))
    assert '"task_beam": Infinity,' in older.read_text()
    assert report.read_results(older) == results


def test_every_json_file_of_the_repository_is_strict_json():
    """The committed results and benchmark figures too (they had bare ``Infinity``: jq and JSON.parse)."""
    root = Path(__file__).parents[2]
    listed = subprocess.run(["git", "ls-files", "*.json"], cwd=root, capture_output=True, text=True, check=True)
    files = listed.stdout.split()
    assert len(files) > 20
    for name in files:
        strict_loads((root / name).read_text())


def test_a_nan_goal_error_is_written_as_strict_json(tmp_path, monkeypatch, capsys):
    row = {"spec": PAIR, "fold": 0, "method": "mean", "answer_error": math.nan, "closed_error": math.inf}
    row |= {"executed_error": 0.5, "executed_mse": 0.25}
    monkeypatch.setattr(goals, "evaluate_goals", lambda *args: [row])
    out = tmp_path / "goals.json"
    assert goals.main(["--specs", PAIR, "--methods", "mean", "--out", str(out)]) == 0
    (written,) = strict_loads(out.read_text())["rows"]
    assert written == {**row, "answer_error": "NaN", "closed_error": "Infinity"}
    assert f"| {PAIR} | mean |" in capsys.readouterr().out


def test_per_pair_leaves_out_a_file_lacking_a_method_and_refuses_if_every_file_does(tmp_path, capsys):
    both, other = tmp_path / "both", tmp_path / "other"
    report.write_results(made_results(("hdb_track", "ip")), both)
    report.write_results(made_results(("hdb", "hdb_track", "ip_mixture")), other)
    paths = [str(other / "results.json"), str(both / "results.json")]
    assert report.main([*paths, "--per-pair", "hdb_track", "ip", "--pairs-target", "1"]) == 0
    out = capsys.readouterr().out
    assert out.count("### ") == 2 and out.count("| hdb_track MSE |") == 2  # both summaries
    assert out.count("| pair (hdb_track / ip) |") == 1 and out.count("better than ip on every pair") == 1
    assert (
        f"--per-pair hdb_track ip left out for {paths[0]}: method 'ip' was not run; "
        "the results hold hdb, hdb_track, ip_mixture"
    ) in out
    with pytest.raises(SystemExit) as stop:
        report.main([paths[0], "--per-pair", "hdb_track", "ip"])
    captured = capsys.readouterr()
    assert stop.value.code == 2 and captured.out == ""  # refused before any table is printed
    assert (
        f"--per-pair hdb_track ip: no results file holds both methods ({paths[0]} holds hdb, hdb_track, ip_mixture)"
    ) in captured.err


def test_the_help_names_every_form_of_pairs_and_the_default_out(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # as wrapped at any width
    options = text[text.index("options:") :]
    pairs = options[options.index("--pairs") : options.index("--conditions")]
    forms = ["HUMAN:ROBOT", "HUMAN:ROBOT@coupled", "handover:FAMILY", "handover:all", *PAIR_SETS]
    for form in [*forms, *(family.name for family in FAMILIES)]:
        assert form in pairs, form
    assert "(default: results, in the current folder)" in text
    for default in ("5 10 15 20 25 35 50 75 90", "hdb ip mean", "1", "recorded", "paper", "10"):
        assert f"(default: {default})" in options, default
