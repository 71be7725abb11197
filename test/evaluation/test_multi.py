"""Many movements in one database: the method must recognise the task (issue 8)."""

import json
import math

import pytest

from hdb_collab.core.methods import make_method
from hdb_collab.core.stream import HumanStream
from hdb_collab.datasets import load_tasks
from hdb_collab.evaluation.cli import main

PAIRS = ["GShape:JShape", "Trapezoid:Worm"]


@pytest.mark.parametrize("name", ["hdb_track", "hdb"])
def test_two_clearly_different_pairs_are_told_apart_from_half_the_movement(name):
    demos = load_tasks(PAIRS)
    assert {d.task for d in demos} == set(PAIRS) and len({d.period for d in demos}) == 1
    for test in demos:
        method = make_method(name).fit([d for d in demos if d is not test])
        stream = HumanStream(test.period, 2)
        half = len(test) // 2
        for k in range(half + 1):
            for state in stream.push(k * test.period, test.human_positions[k]).states:
                method.observe(state)
        prediction = method.predict(test.robot[half])
        assert prediction.task == test.task, test.name
        assert 0.5 < prediction.task_confidence <= 1.0


def test_the_multi_mode_writes_the_task_fields_and_figures(tmp_path):
    arguments = ["--multi", "--pairs", *PAIRS, "--conditions", "10", "50", "--methods", "hdb_track", "mean"]
    assert main([*arguments, "--out", str(tmp_path), "--jobs", "2"]) == 0
    document = json.loads((tmp_path / "results.json").read_text())
    assert document["config"]["multi"] is True
    assert len(document["runs"]) == 14 * 2 * 2
    for run in document["runs"]:
        assert {"task_true", "task_recognised", "mse_oracle"} <= set(run)
        assert run["task_true"] in PAIRS and math.isfinite(run["mse"]) and math.isfinite(run["mse_oracle"])
    summary = document["summary"]["hdb_track"]["50"]
    assert summary["task_accuracy"] == 1.0 and math.isfinite(summary["mse_oracle_mean"])
    assert document["summary"]["mean"]["50"]["task_accuracy"] == 0.0  # it cannot tell tasks
    header = (tmp_path / "results.csv").read_text().splitlines()[0]
    assert header.endswith("task_true,task_recognised,mse_oracle")
    for figure in ("fig7_task_accuracy.png", "fig8_confusion.png"):
        assert (tmp_path / figure).stat().st_size > 5_000


def test_a_spec_holding_several_tasks_is_one_pair_outside_multi_mode():
    """``handover:all`` holds the three families as tasks; evaluated as one spec, every one of its
    72 demonstrations is a fold of it."""
    from hdb_collab.evaluation.runner import EvaluationConfig, evaluate

    results = evaluate(EvaluationConfig(pairs=("handover:all",), conditions=(50,), methods=("mean",)), progress=False)
    assert sorted({run["fold"] for run in results.runs}) == list(range(72))


def test_in_multi_mode_a_spec_holding_several_tasks_stands_for_its_tasks():
    """``--multi --pairs handover:all`` looked for folds of a task named ``handover:all`` and raised
    an IndexError; it is the three families, each a task of the one database."""
    from hdb_collab.evaluation.runner import EvaluationConfig, evaluate

    families = ("handover:chest", "handover:bin", "handover:shelf")
    runs = {}
    for pairs in (("handover:all",), families):
        config = EvaluationConfig(pairs=pairs, conditions=(50,), methods=("mean",), multi=True)
        results = evaluate(config, progress=False)
        assert sorted(results.config.pairs) == sorted(families)
        runs[pairs] = sorted((run["pair"], run["fold"], run["task_true"], run["mse"]) for run in results.runs)
    assert runs[("handover:all",)] == runs[families]
    assert len(runs[families]) == 72 and {pair for pair, _, task, _ in runs[families] if pair == task} == set(families)


def test_a_pair_given_twice_is_refused_and_a_spaced_spec_is_its_own_task():
    """A repeated pair would count its folds twice and, in multi mode, train on copies of the left-out
    demonstration; specs overlapping in their demonstrations likewise."""
    from hdb_collab.core.demonstrations import DemonstrationError
    from hdb_collab.evaluation.runner import EvaluationConfig, FoldTask, run_fold

    with pytest.raises(ValueError, match="pairs must not repeat: 'GShape:JShape'"):
        EvaluationConfig(pairs=("GShape:JShape", " GShape : JShape"))
    with pytest.raises(DemonstrationError, match="'handover:chest#0' more than once"):
        load_tasks(["handover:all", "handover:chest"])
    # One person's movement in two tasks: a left-out GShape:JShape demo's twin, GShape:Worm's, was
    # in training, and the task could not be told from the person.
    for twins in (["GShape:JShape", "GShape:Worm"], ["GShape:JShape", "GShape:JShape@coupled"]):
        with pytest.raises(DemonstrationError, match=r"GShape:JShape#0 and \S+ have the same human movement"):
            load_tasks(twins)
    config = EvaluationConfig(pairs=("GShape: JShape", PAIRS[1]), conditions=(10,), methods=("mean",), multi=True)
    assert config.pairs == tuple(PAIRS)
    runs, _ = run_fold(FoldTask(config, config.pairs[0], 3, {"mean": lambda: make_method("mean")}))
    assert [run["task_true"] for run in runs] == ["GShape:JShape"]
