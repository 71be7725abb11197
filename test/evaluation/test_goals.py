"""Goal errors (the tool against the handover point, a coupled pair's goal) and the runner's 3-D figures."""

import numpy as np
import pytest

from hdb_collab.core.methods import make_method
from hdb_collab.datasets import load_pair
from hdb_collab.datasets.handover import HandoverConfig, generated
from hdb_collab.evaluation import EvaluationConfig, evaluate
from hdb_collab.evaluation.figures import write_figures
from hdb_collab.evaluation.goals import GoalRecorder, fold_errors, goal_table, half_way, task_setting
from hdb_collab.evaluation.runner import answer

SPEC = "handover:bin"


def test_half_way_is_the_middle_of_the_hand_movement():
    demo = generated()[30]
    k = half_way(demo, HandoverConfig().period)
    assert abs(k * HandoverConfig().period - (demo.hand_start + demo.hand_arrival) / 2) <= HandoverConfig().period


def test_the_recorded_goal_is_where_the_answer_ends():
    demos = load_pair(SPEC)
    method = GoalRecorder(make_method("ip")).fit(demos[1:])
    for state in demos[0].human[:80]:
        method.observe(state)
    trajectory, _, _ = answer(method, demos[0].robot[79], demos[0].period)
    np.testing.assert_array_equal(method.goals[80], trajectory.positions[-1])


def test_fold_errors_measure_the_tool_against_the_handover_point():
    (row,) = fold_errors(SPEC, 2, ["mean"])
    demos = load_pair(SPEC)
    training = [d for i, d in enumerate(demos) if i != 2]
    end = np.mean([d.robot_positions[-1] for d in training], axis=0)  # the mean demonstration's goal
    truth = [d for d in generated() if d.demonstration.name == demos[2].name][0]
    miss = np.linalg.norm(HandoverConfig().robot().tool_position(end) - truth.handover_point)
    # The mean baseline ignores the robot's state: its answers all end there, and so does the robot.
    for key in ("answer_error", "closed_error", "executed_error"):
        assert row[key] == pytest.approx(miss, abs=1e-6), key  # the true tool ends on the point to 1e-7 m
    assert row["executed_mse"] > 0 and 0 < row["observed_percent"] < 100
    assert "| handover:bin | mean |" in goal_table([row])


def test_the_runner_draws_a_handover_spec(tmp_path):
    config = EvaluationConfig(pairs=(SPEC,), conditions=(25, 50), methods=("mean",))
    results = evaluate(config, progress=False)
    assert len(results.runs) == 2 * len(load_pair(SPEC))
    paths = write_figures(results, tmp_path)
    assert (tmp_path / "fig4_handover-bin.png") in paths
    assert (tmp_path / "fig4_handover-bin.png").stat().st_size > 10_000


def test_a_handover_s_true_goal_is_its_handover_point():
    demos = load_pair(SPEC)
    k, task = task_setting(SPEC, demos[4])
    truth = [d for d in generated() if d.demonstration.name == demos[4].name][0]
    np.testing.assert_allclose(task(demos[4].robot_positions[-1]), truth.handover_point, atol=1e-6)
    assert k == half_way(truth, demos[4].period)


def test_a_coupled_pair_s_goal_is_the_mirrored_human_end():
    spec = "Leaf_1:Leaf_2@coupled"
    (row,) = fold_errors(spec, 1, ["mean"])
    demos = load_pair(spec)
    k, task = task_setting(spec, demos[1])
    assert k == round(0.5 * (len(demos[1]) - 1))
    end = np.mean([d.robot_positions[-1] for i, d in enumerate(demos) if i != 1], axis=0)
    assert row["executed_error"] == pytest.approx(np.linalg.norm(end + demos[1].human_positions[-1]), abs=1e-9)


@pytest.mark.parametrize(
    ("argv", "reason"),
    [
        (["--methods", "nosuch"], "unknown method(s) ['nosuch']"),  # was a bare KeyError
        (["--jobs", "0"], "--jobs must be at least 1"),
        (["--specs", "handover:nope"], "unknown handover family 'nope'"),
        (["--out", "{file}/goals.json"], "{file} is a file, not a folder"),  # found after every fold before
    ],
)
def test_an_unusable_command_line_is_refused_with_the_reason(argv, reason, capsys, tmp_path, monkeypatch):
    from hdb_collab.evaluation import goals

    monkeypatch.setattr(goals, "evaluate_goals", lambda *args: pytest.fail("a fold ran"))
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    with pytest.raises(SystemExit) as stop:
        goals.main(["--out", str(tmp_path / "goals.json"), *(a.format(file=a_file) for a in argv)])
    assert stop.value.code == 2
    assert reason.format(file=a_file) in capsys.readouterr().err
    assert not (tmp_path / "goals.json").exists()
