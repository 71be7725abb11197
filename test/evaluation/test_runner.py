import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from hdb_collab.core.methods import METHODS, Prediction
from hdb_collab.core.metrics import arc_length_mse, time_aligned_mse
from hdb_collab.core.synthesis import synthesise
from hdb_collab.core.trajectory import TimedPath
from hdb_collab.datasets import DEFAULT_PAIRS, HELDOUT_PAIRS, load_pair
from hdb_collab.evaluation import EvaluationConfig, Results, evaluate, report
from hdb_collab.evaluation.cli import expand_pairs, main
from hdb_collab.evaluation.runner import PROTOCOLS, condition_samples, run_closed_loop, run_paper

PAIR = "Leaf_1:Leaf_2"
SUMMARY_KEYS = {"mse_mean", "mse_std", "seconds_median", "seconds_mean", "seconds_std"}


class Oracle:
    """Test-only: knows the left-out demonstration and answers with its true robot remainder."""

    name = "oracle"

    def __init__(self, pair: str = PAIR) -> None:
        self.pair = pair

    def fit(self, demos):
        names = {d.name for d in demos}
        (self.truth,) = [d for d in load_pair(self.pair) if d.name not in names]
        return self

    def reset(self):
        self.observed = 0

    def observe(self, human_state):
        self.observed += 1

    def predict(self, robot_state):
        remainder = self.truth.robot_positions[self.observed - 1 :]
        times = np.arange(len(remainder)) * self.truth.period
        return Prediction(robot_path=TimedPath(times, remainder, float(times[-1])))


class Stay:
    """Test-only: always answers with the robot's current joints."""

    name = "stay"

    def fit(self, demos):
        return self

    def reset(self):
        pass

    def observe(self, human_state):
        pass

    def predict(self, robot_state):
        return Prediction(robot_path=TimedPath([0.0], [robot_state[0::2]], 0.0))


def check_document(out, protocol, methods, conditions):
    document = json.loads((out / "results.json").read_text())
    assert document["protocol"] == protocol and document["timing"] == "recorded"
    assert document["pairs"] == [PAIR] and document["methods"] == methods and document["conditions"] == conditions
    assert len(document["runs"]) == 7 * len(conditions) * len(methods)
    for run in document["runs"]:
        assert set(run) == {"pair", "fold", "condition", "method", "mse", "seconds"}
        assert math.isfinite(run["mse"]) and run["mse"] >= 0 and 0 < run["seconds"] < 1
    assert {(r["fold"], r["condition"], r["method"]) for r in document["runs"]} == {
        (f, c, m) for f in range(7) for c in conditions for m in methods
    }
    for method in methods:
        assert set(document["summary"][method]) == {str(c) for c in conditions}
        for stats in document["summary"][method].values():
            assert set(stats) == SUMMARY_KEYS and all(math.isfinite(v) for v in stats.values())
    assert document["config"]["protocol"] == protocol
    assert set(document["config"]["method_parameters"]) == set(methods)
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert csv_lines[0] == "pair,fold,condition,method,mse,seconds" and len(csv_lines) == 1 + len(document["runs"])
    for name in ("fig4_Leaf_1-Leaf_2.png", "fig5_mse.png", "fig6_time.png"):
        assert (out / name).stat().st_size > 10_000
    return document


def test_the_paper_protocol_writes_results_and_figures(tmp_path, capsys):
    arguments = ["--pairs", PAIR, "--conditions", "10", "50", "--out", str(tmp_path), "--jobs", "2"]
    assert main([*arguments, "--option", "mean", "phase_samples=50"]) == 0
    document = check_document(tmp_path, "paper", ["hdb", "ip", "mean"], [10, 50])
    assert document["config"]["method_parameters"]["mean"]["phase_samples"] == 50
    assert "executed" not in document
    assert "| ip MSE |" in capsys.readouterr().out
    assert Results.from_json(document).summary() == document["summary"]
    assert report.main([str(tmp_path / "results.json"), "--per-pair", "hdb", "ip"]) == 0
    assert f"| {PAIR} | " in capsys.readouterr().out
    results = Results.from_json(document)
    readme = tmp_path / "README.md"
    readme.write_text(
        "before\n<!-- results: results.json -->\n| stale |\n<!-- /results -->\n"
        "<!-- results: results.json per-pair hdb ip -->\n<!-- /results -->\n"
        "<!-- results: results.json pairs-target hdb ip 1 -->\n<!-- /results -->\nafter\n"
    )
    beside = tmp_path / "docs" / "more.md"  # a second document: its block's path is relative to it
    beside.parent.mkdir()
    beside.write_text("<!-- results: ../results.json -->\n<!-- /results -->\n")
    assert report.main(["--readme", str(readme), str(beside)]) == 0
    assert (
        beside.read_text()
        == f"<!-- results: ../results.json -->\n{report.markdown_summary(results)}\n<!-- /results -->\n"
    )
    assert readme.read_text() == (
        f"before\n<!-- results: results.json -->\n{report.markdown_summary(results)}\n<!-- /results -->\n"
        f"<!-- results: results.json per-pair hdb ip -->\n{report.markdown_per_pair(results, 'hdb', 'ip')}\n"
        "<!-- /results -->\n"
        "<!-- results: results.json pairs-target hdb ip 1 -->\n"
        f"{report.markdown_pairs_target(results, 'hdb', 'ip', 1)}\n"
        "<!-- /results -->\nafter\n"
    )
    for malformed in ("per-pair hdb", "pairs-target hdb ip"):
        with pytest.raises(ValueError, match="pairs-target FIRST SECOND AT_LEAST"):
            report.render_readme(f"<!-- results: results.json {malformed} -->\n<!-- /results -->", tmp_path)
    with pytest.raises(ValueError, match="method 'hdb_track' was not run; the results hold hdb, ip, mean"):
        report.render_readme("<!-- results: results.json per-pair hdb_track ip -->\n<!-- /results -->", tmp_path)
    capsys.readouterr()
    for arguments, reason in (
        (["--per-pair", "ip", "hdb_track"], "no results file holds both methods"),
        (["--pairs-target", "8"], "give --per-pair FIRST SECOND"),
    ):
        with pytest.raises(SystemExit):
            report.main([str(tmp_path / "results.json"), *arguments])
        assert reason in capsys.readouterr().err


def test_the_readme_tables_are_those_of_the_committed_results():
    """Every result table of the README and docs/ is generated from the results.json it names; a copy
    typed by hand drifts."""
    root = Path(__file__).resolve().parents[2]
    documents = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    texts = {document: document.read_text() for document in documents}
    assert texts[root / "README.md"].count("<!-- results: ") >= 2
    assert sum(text.count("<!-- results: ") for text in texts.values()) >= 10
    for document, text in texts.items():
        assert report.render_readme(text, document.parent) == text, (
            f"{document.name} has drifted; run: python -m hdb_collab.evaluation.report --readme README.md docs/*.md"
        )


def test_the_closed_loop_protocol_writes_executed_errors(tmp_path):
    arguments = ["--pairs", PAIR, "--conditions", "15", "75", "--out", str(tmp_path), "--protocol", "closed_loop"]
    assert main([*arguments, "--methods", "all", "--update-every", "25"]) == 0
    document = check_document(tmp_path, "closed_loop", sorted(METHODS), [15, 75])
    assert document["config"]["update_every"] == 25
    assert len(document["executed"]) == 7 * len(METHODS)
    for row in document["executed"]:
        assert set(row) == {"pair", "fold", "method", "executed_mse", "executed_tmse"}
        assert math.isfinite(row["executed_mse"]) and math.isfinite(row["executed_tmse"])


@pytest.fixture(scope="module")
def oracle_runs():
    config = EvaluationConfig(pairs=(PAIR,), conditions=(20, 60), methods=("oracle", "stay"), protocol="closed_loop")
    return evaluate(config, {"oracle": Oracle, "stay": Stay}, progress=False)


def test_in_closed_loop_the_true_remainder_is_executed_almost_exactly(oracle_runs):
    """What is left is the DMP re-encoding of each answer (a sharp start is smoothed): < 1 % of standing still."""
    oracle = {e["fold"]: e for e in oracle_runs.executed if e["method"] == "oracle"}
    stay = {e["fold"]: e for e in oracle_runs.executed if e["method"] == "stay"}
    assert sorted(oracle) == sorted(stay) == list(range(7))
    for fold, row in oracle.items():
        for key in ("executed_mse", "executed_tmse"):
            assert row[key] < 0.01 * stay[fold][key], (row, stay[fold])
    assert np.mean([row["executed_mse"] for row in oracle.values()]) < 1.0
    assert max(r["mse"] for r in oracle_runs.runs if r["method"] == "oracle") < 0.3


def test_in_closed_loop_standing_still_costs_the_error_of_standing_still(oracle_runs):
    demos = load_pair(PAIR)
    for row in (e for e in oracle_runs.executed if e["method"] == "stay"):
        truth = demos[row["fold"]].robot_positions
        still = np.repeat(truth[:1], len(truth), axis=0)
        assert row["executed_mse"] == pytest.approx(arc_length_mse(still, truth), rel=1e-9)
        assert row["executed_tmse"] == pytest.approx(time_aligned_mse(still, truth), rel=1e-3)
    for run in (r for r in oracle_runs.runs if r["method"] == "stay"):
        truth = demos[run["fold"]].robot_positions
        k = int(round(run["condition"] / 100 * (len(truth) - 1)))
        assert run["mse"] == pytest.approx(arc_length_mse(truth[:1], truth[k:]), rel=1e-9)


def test_a_pair_sets_name_stands_for_its_pairs():
    assert expand_pairs(["heldout"]) == list(HELDOUT_PAIRS)
    assert expand_pairs([PAIR, "default"]) == [PAIR, *DEFAULT_PAIRS]


def test_unknown_names_are_refused_before_anything_runs(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--pairs", "GShape:Nope", "--out", str(tmp_path)])
    assert "unknown LASA shape 'Nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--pairs", "heldot", "--out", str(tmp_path)])
    assert "--pairs heldot: neither a pair HUMAN:ROBOT nor a set of pairs (default, heldout)" in capsys.readouterr().err
    for option, reason in ((["ip", "n_basis=10"], "ip is not among the methods run"), (["mean", "x=1"], "'x'")):
        with pytest.raises(SystemExit):
            main(["--pairs", PAIR, "--methods", "mean", "--option", *option, "--out", str(tmp_path)])
        assert reason in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown method"):
        evaluate(EvaluationConfig(pairs=(PAIR,), methods=("magic",)), progress=False)


def test_conditions_given_out_of_order_are_run_and_plotted_in_order():
    """Fig. 5's second panel leaves out the first two conditions: given as 50 5 10, it left out 50 and 5."""
    assert EvaluationConfig(conditions=(50, 5, 10)).conditions == (5, 10, 50)


class SlowToObserve(Stay):
    """Test-only: recognises in ``observe``, as hdb_track's forward recursion does, taking 2 ms a state."""

    def observe(self, human_state):
        time.sleep(0.002)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_an_answers_time_is_the_whole_update_with_the_observe_it_follows(protocol):
    """Timed as predict + synthesise alone, hdb_track's recognition (per sample, in observe) was left out."""
    config = EvaluationConfig(pairs=(PAIR,), conditions=(10, 50), methods=("slow",), protocol=protocol)
    demo = load_pair(PAIR)[0]
    method = SlowToObserve().fit([])
    scores = run_paper(method, demo, config) if protocol == "paper" else run_closed_loop(method, demo, config)[0]
    assert all(score.seconds >= 0.002 for score in scores), scores


class Spy:
    """Test-only: records, at every ``predict``, how many human states it has observed, the robot state
    it is given and the path it answers (a straight line to the demonstration's last robot position)."""

    name = "spy"

    def __init__(self, goal: np.ndarray) -> None:
        self.goal = np.array(goal, dtype=float)

    def fit(self, demos):
        return self

    def reset(self):
        self.observed, self.calls = 0, []

    def observe(self, human_state):
        self.observed += 1

    def predict(self, robot_state):
        path = TimedPath([0.0, 1.0], [robot_state[0::2], self.goal], 1.0)
        self.calls.append((self.observed, np.array(robot_state, dtype=float), path))
        return Prediction(robot_path=path)


def test_in_the_paper_protocol_an_answer_starts_at_the_last_observed_true_state_and_is_scored_on_the_remainder():
    """DESIGN.md 6: the method is given the left-out robot demo's state at instant k (not its first state),
    and the synthesised trajectory is compared with that demo's robot positions from k to the end."""
    demo = load_pair(PAIR)[0]
    config = EvaluationConfig(pairs=(PAIR,), conditions=(10, 50, 90), methods=("spy",))
    spy = Spy(demo.robot_positions[-1]).fit([])
    scores = run_paper(spy, demo, config)
    targets = condition_samples(config.conditions, len(demo))
    assert [observed for observed, _, _ in spy.calls] == [k + 1 for k in targets]  # humans 0..k observed
    assert len(scores) == len(targets)
    for k, (_, state, path), score in zip(targets, spy.calls, scores, strict=True):
        assert not np.allclose(demo.robot[k], demo.robot[0])  # the state at k is not the first one
        np.testing.assert_array_equal(state, demo.robot[k])
        trajectory = synthesise(path, demo.robot[k][0::2], demo.period, current_velocity=demo.robot[k][1::2])
        assert score.mse == arc_length_mse(trajectory.positions, demo.robot_positions[k:], config.arc_points)
        assert score.mse != arc_length_mse(trajectory.positions, demo.robot_positions, config.arc_points)


def test_in_the_paper_protocol_the_true_remainder_from_the_true_state_scores_almost_nothing():
    """Answered with the left-out robot demo's own remainder, only the DMP re-encoding is left: < 1 % of
    standing still, at every fold and condition (from the demo's first state, or scored against the
    whole demo, the oracle's error is a third of standing still's or more)."""
    config = EvaluationConfig(pairs=(PAIR,), conditions=(5, 20, 50, 90), methods=("oracle", "stay"))
    demos = load_pair(PAIR)
    for fold, test in enumerate(demos):
        training = [d for d in demos if d.name != test.name]
        oracle = run_paper(Oracle().fit(training), test, config)
        stay = run_paper(Stay().fit(training), test, config)
        for condition, right, still in zip(config.conditions, oracle, stay, strict=True):
            assert right.mse < 0.01 * still.mse, (fold, condition, right.mse, still.mse)
