"""``make demo``'s command line and summary, without running the pipeline (test/nodes/test_pipeline.py runs it)."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from hdb_collab import demo
from hdb_collab.bags import read_demonstration
from hdb_collab.datasets.handover import DEFAULT_SEED, HandoverConfig, generate, load_handover
from hdb_collab.demo import PipelineResult, accounting_lines
from hdb_collab.live.accounting import recogniser_counts, recogniser_line, synthesiser_counts, synthesiser_line
from hdb_collab.live.processes import ProcessError


def _result(method: str = "hdb", options: tuple[str, ...] = ()) -> PipelineResult:
    return PipelineResult(
        pair="GShape_JShape",
        left_out=6,
        poses=1085,
        window_updates=1081,
        paths=1069,
        trajectories=1066,
        missing_paths=12,
        missing_trajectories=3,
        recogniser=recogniser_counts(recogniser_line(1081, 1069, 8, 0, 0, 2, 5)),
        synthesiser=synthesiser_counts(synthesiser_line(1070, 1066, 0, 2, 0, 1, 0, 1)),
        method=method,
        method_options=list(options),
    )


def test_the_demo_summary_says_what_became_of_every_update_and_path():
    summary = "\n".join(accounting_lines(_result()))
    assert "1069 updates answered, 8 superseded by a newer pose" in summary
    assert "0 failed, 2 unsent at shutdown, 2 lost; 5 poses dropped by a full queue (oldest first)" in summary
    assert "1070 paths -> 1066 trajectories, 2 paths superseded by a newer one" in summary
    assert "1 too old (max_path_age), 0 malformed, 1 unsent at shutdown" in summary
    assert "0 without a known start, 1 too old (max_path_age)" in summary


def test_the_demo_runs_the_method_and_options_it_is_given(monkeypatch, capsys, tmp_path):
    calls = []

    def run_pipeline(bags, left_out, out, domain, *, method, method_options):
        calls.append((Path(bags).name, left_out, out, method, list(method_options)))
        return _result(method, tuple(method_options)), None

    monkeypatch.setattr(demo, "run_pipeline", run_pipeline)
    monkeypatch.setattr(demo, "ros_domain", lambda: _Domain())
    argv = ["--method", "hdb_track", "--option", "sharpness=1", "--option", "blend_tasks=1", "--out", str(tmp_path)]
    assert demo.main(argv) == 0
    assert calls == [("GShape_JShape", 6, tmp_path, "hdb_track", ["sharpness=1", "blend_tasks=1"])]
    printed = capsys.readouterr().out
    assert "method hdb_track (sharpness=1, blend_tasks=1)" in printed
    assert "8 superseded by a newer pose" in printed


class _Domain:
    def __enter__(self) -> int:
        return 0

    def __exit__(self, *exc: object) -> None:
        return None


def _usage_error(main, argv, capsys) -> str:
    """What ``main(argv)`` says as it exits with argparse's usage error (status 2)."""
    try:
        main(argv)
    except SystemExit as stop:
        assert stop.code == 2
        return capsys.readouterr().err
    raise AssertionError(f"{argv} was accepted")


def test_the_demo_refuses_an_unusable_command_line_before_it_builds_anything(capsys, tmp_path):
    out = ["--out", str(tmp_path)]
    for argv, reason in (
        (["--left-out", "7"], "left_out must index one of the 7 bags of bags/GShape_JShape (0-6), got 7"),
        (["--left-out", "-1"], "got -1"),  # not Python's last bag: that would train on the replayed one
        (["--method", "nosuch"], "argument --method: invalid choice: 'nosuch'"),
        (["--method", "hdb_track", "--option", "blend_tasks=0"], "--option: hdb_track options"),
        # A setting of hdb's own that the recogniser refuses: it exited 1 once the model was built.
        (["--option", "window=5"], "--option: method hdb takes no method_options"),
    ):
        assert reason in _usage_error(demo.main, argv + out, capsys), argv
    assert not any(tmp_path.iterdir())


def test_the_handover_demo_refuses_unusable_options_before_it_builds_anything(capsys, tmp_path):
    from hdb_collab import demo_handover

    error = _usage_error(demo_handover.main, ["--option", "nope=1", "--out", str(tmp_path)], capsys)
    assert "'nope' is not a setting of it" in error
    # The data set's own seed draws each family's first training reach again: not an unseen handover.
    error = _usage_error(demo_handover.main, ["--seed", str(DEFAULT_SEED), "--out", str(tmp_path)], capsys)
    assert f"--seed {DEFAULT_SEED} is the committed handover data set's" in error
    assert not any(tmp_path.iterdir())
    # Why: that seed's chest handover is the training chest#0's reach, but for tracker noise (within
    # 8 mm; another seed's is 12 cm away).
    chest = next(d for d in generate(HandoverConfig(demos_per_family=1), DEFAULT_SEED) if d.family == "chest")
    seen = load_handover("chest")[0].human_positions
    assert chest.demonstration.human_positions.shape == seen.shape
    assert np.abs(chest.demonstration.human_positions - seen).max() < 0.01


def test_the_handover_demo_replays_the_handover_of_the_seed_it_is_given(monkeypatch, tmp_path):
    """The unseen bag was kept under one name for every seed: a second seed replayed the first's poses."""
    from hdb_collab import demo_handover

    replayed = []

    def run_live(training, test_bag, out, domain, **options):
        replayed.append(read_demonstration(test_bag, human_axes=("x", "y", "z")).human)
        raise _Stop

    monkeypatch.setattr(demo_handover, "run_live", run_live)
    for seed in (1009, 42):
        try:
            demo_handover.run_handover(Path("bags/handover"), "chest", "hdb_track", tmp_path, 0, seed)
        except _Stop:
            pass
    assert replayed[0].shape != replayed[1].shape or not np.allclose(replayed[0], replayed[1])


class _Stop(Exception):
    pass


REPO = Path(__file__).parents[1]


def _no_pipeline(monkeypatch) -> None:
    def run_pipeline(*arguments, **options):
        raise AssertionError("the pipeline was started")

    monkeypatch.setattr(demo, "run_pipeline", run_pipeline)
    monkeypatch.setattr(demo, "ros_domain", lambda: _Domain())


def test_the_demo_refuses_an_out_it_cannot_write_before_it_builds_anything(monkeypatch, capsys, tmp_path):
    """A regular file (FileExistsError) or a folder under one (the machine runs as root: nothing else
    is unwritable; PermissionError elsewhere): tracebacks once the pipeline had started."""
    _no_pipeline(monkeypatch)
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder\n")
    for out in (a_file, a_file / "sub"):
        error = _usage_error(demo.main, ["--out", str(out)], capsys)
        assert "Traceback" not in error and f"error: --out {out}" in error, error
    assert a_file.read_text() == "not a folder\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_the_demo_usage_names_the_command_that_runs_it(capsys, tmp_path):
    assert _usage_error(demo.main, ["--method", "nosuch"], capsys).startswith("usage: python -m hdb_collab.demo ")


class _FailingBuilder:
    """A ``ProcessGroup`` whose builder fails as the real one does, with its log's tail."""

    def __init__(self, domain: int, logs: Path) -> None:
        logs.mkdir(parents=True, exist_ok=True)

    def __enter__(self) -> "_FailingBuilder":
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, name: str, command: list[str], timeout: float) -> int:
        raise ProcessError(
            f"{name} exited with 1:\n\x1b[37;1mRTPS noise\x1b[m\n[ERROR] [1.0] [hdb_builder]: bad bag x: truncated\n"
            "[FATAL] [1.1] [hdb_builder]: no good bags: nothing to build from\n"
        )


def _previous_run(out: Path) -> dict[str, str]:
    """What a finished run left in ``out`` (its bag stands in for the real one), as path: text."""
    files = {"demo.json": '{"live_mse": 1.0}\n', "demo.png": "png", "model.hdb": "model", "run/metadata.yaml": "bag"}
    for name, text in files.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
    return files


def _contents(out: Path) -> dict[str, str]:
    return {str(p.relative_to(out)): p.read_text() for p in out.rglob("*") if p.is_file() and "logs" not in p.parts}


@pytest.mark.parametrize("failure", ["left-out bag truncated", "builder fails"])
def test_a_failed_demo_leaves_the_previous_results_untouched(failure, monkeypatch, capsys, tmp_path):
    """The previous run's bag was deleted as the run began: a failed run left demo.json without it."""
    bags, out = tmp_path / "GShape_JShape", tmp_path / "out"
    shutil.copytree(REPO / "bags" / "GShape_JShape", bags)
    if failure == "builder fails":
        monkeypatch.setattr(demo, "ProcessGroup", _FailingBuilder)
        reason, argv = "error: hdb_builder exited with 1: [FATAL] [1.1] [hdb_builder]: no good bags", []
    else:
        with open(bags / "demo_0" / "demo_0.mcap", "r+b") as mcap:
            mcap.truncate(5000)
        reason, argv = "demo_0.mcap is truncated or corrupt", ["--left-out", "0"]
    monkeypatch.setattr(demo, "ros_domain", lambda: _Domain())
    out.mkdir()
    previous = _previous_run(out)
    error = _usage_error(demo.main, ["--bags", str(bags), "--out", str(out), *argv], capsys)
    assert "Traceback" not in error and reason in error, error
    assert _contents(out) == previous  # and nothing else: no temporary folder either
