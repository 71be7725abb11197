"""``make demo``'s command line, summary and stop signals, without running the whole pipeline
(test/nodes/test_pipeline.py runs it)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hdb_collab import demo
from hdb_collab.bags import read_demonstration
from hdb_collab.core.stop_signals import Interrupted, stop_on_signals
from hdb_collab.datasets.handover import DEFAULT_SEED, HandoverConfig, generate, load_handover
from hdb_collab.demo import PipelineResult, accounting_lines
from hdb_collab.live import processes
from hdb_collab.live.accounting import recogniser_counts, recogniser_line, synthesiser_counts, synthesiser_line
from hdb_collab.live.processes import ProcessError, ProcessGroup
from hdb_collab.live.recorded_run import RecordedRun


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


def test_a_usage_error_found_once_out_is_made_leaves_no_out_behind(capsys, tmp_path):
    """A bad ``--left-out`` is found once ``--out`` is made: it left an empty ``--out`` (and the folders above)."""
    out = tmp_path / "new" / "demo"
    assert "got 7" in _usage_error(demo.main, ["--left-out", "7", "--out", str(out)], capsys)
    assert not any(tmp_path.iterdir())


def test_the_demo_run_from_elsewhere_says_where_its_bags_are(monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    error = _usage_error(demo.main, ["--out", "out"], capsys)
    assert "--bags: there is no bags/GShape_JShape here: run from the repository's root or give --bags" in error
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


STOPS_ITS_PARENT = (  # a child that answers its SIGINT by sending its parent SIGTERM, then exits
    "import os, signal\n"
    "signal.signal(signal.SIGINT, lambda *_: (os.kill(os.getppid(), signal.SIGTERM), os._exit(0)))\n"
    "print('ready', flush=True)\n"
    "signal.pause()\n"
)


@pytest.mark.parametrize("when", ["starting", "stopping"])
def test_a_stop_signal_as_children_start_or_stop_leaves_none_running(when, domain, monkeypatch, tmp_path):
    """Raised in ``Popen`` after the fork, a stop left that child unknown to its group, running;
    raised while ``close`` stopped one child, it left the others running."""
    started: list[subprocess.Popen] = []

    class SignalledAfterFork(subprocess.Popen):
        def __init__(self, *arguments, **options) -> None:
            super().__init__(*arguments, **options)
            started.append(self)
            signal.raise_signal(signal.SIGTERM)

    try:
        with stop_on_signals() as requested, pytest.raises(Interrupted):
            with requested.raising(Interrupted), ProcessGroup(domain, tmp_path / "logs") as group:
                if when == "starting":
                    monkeypatch.setattr(processes.subprocess, "Popen", SignalledAfterFork)
                    group.start("sleeper", ["sleep", "60"])
                else:
                    started.append(group.start("sleeper", ["sleep", "60"]))
                    started.append(group.start("stopper", [sys.executable, "-c", STOPS_ITS_PARENT]))
                    group.wait_for_log("stopper", "ready", 30)
        assert [child.args for child in started if child.poll() is None] == []
    finally:
        for child in started:
            child.kill()
            child.wait()


class _Nodes:
    """A ``ProcessGroup`` without processes: the builder saves ``db``, the recorder leaves a bag folder."""

    def __init__(self, logs: Path, db) -> None:
        logs.mkdir(parents=True, exist_ok=True)
        self.db = db

    def __enter__(self) -> "_Nodes":
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def run(self, name: str, command: list[str], timeout: float) -> int:
        if name == "hdb_builder":
            self.db.save(next(a.removeprefix("output:=") for a in command if a.startswith("output:=")))
        return 0

    def start(self, name: str, command: list[str]) -> None:
        if name == "hdb_record":
            Path(command[3]).mkdir()
            (Path(command[3]) / "metadata.yaml").write_text("new bag")

    def wait_for_log(self, *arguments: object) -> None:
        return None

    def stop(self, name: str) -> None:
        return None

    def alive(self, name: str) -> bool:
        return True


@pytest.mark.parametrize("step", ["drawing the figure", "putting the results in place"])
def test_a_stop_signal_as_the_results_are_written_leaves_the_previous_or_all_the_new(
    step, database, monkeypatch, capsys, tmp_path
):
    """The model and the bag were put in place before the figure and the JSON were written: a stop
    meanwhile left a new bag beside the previous run's figure and summary. Here the nodes are stand-ins;
    the run's analysis, its staging and putting in place are the demo's own."""
    bags, out = REPO / "bags" / "GShape_JShape", tmp_path / "out"
    truth = read_demonstration(bags / "demo_6")
    none = np.zeros(0, dtype=np.int64)
    recorded = RecordedRun(
        truth.stamps, truth.stamps, truth.human, none, [], none, none, [], truth.stamps, truth.robot, []
    )
    monkeypatch.setattr(demo, "ProcessGroup", lambda domain, logs: _Nodes(logs, database))
    monkeypatch.setattr(demo, "RecordedRun", SimpleNamespace(read=lambda bag, axes, joints: recorded))
    monkeypatch.setattr(demo, "run_closed_loop", lambda *arguments: SimpleNamespace(positions=truth.robot))
    counts = {recogniser_counts: _result().recogniser, synthesiser_counts: _result().synthesiser}
    monkeypatch.setattr(demo, "_closing_counts", lambda read, log: counts[read])
    monkeypatch.setattr(demo, "_wait_for_graph", lambda domain, timeout: None)
    monkeypatch.setattr(demo, "SETTLE", 0.0)
    monkeypatch.setattr(demo, "ros_domain", lambda: _Domain())
    put_in_place = demo.put_in_place

    def figure(live, png: Path) -> None:
        if step == "drawing the figure":
            signal.raise_signal(signal.SIGINT)
        png.write_text("new png")

    def first_put_in_place(*arguments, **options) -> None:
        put_in_place(*arguments, **options)
        monkeypatch.setattr(demo, "put_in_place", put_in_place)
        os.kill(os.getpid(), signal.SIGINT)  # to the process, as Ctrl-C: any thread (numpy's) may take it

    monkeypatch.setattr(demo, "_figure", figure)
    if step == "putting the results in place":
        monkeypatch.setattr(demo, "put_in_place", first_put_in_place)
    out.mkdir()
    previous = _previous_run(out)
    with stop_on_signals():  # a signal the demo does not take is only recorded here: pytest's Ctrl-C it is not
        code = demo.main(["--bags", str(bags), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 130 and err == f"{INTERRUPTED.format('demo', 'SIGINT', out)}\n", (code, err)
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]
    if step == "drawing the figure":
        assert _contents(out) == previous
    else:  # the signal waits until all the new results are in place
        new = {name: (out / name).read_bytes() for name in previous}
        assert (new["demo.png"], new["run/metadata.yaml"]) == (b"new png", b"new bag")
        assert json.loads(new["demo.json"])["pair"] == "GShape_JShape"
        assert demo.HierarchicalDatabase.load(out / "model.hdb").joint_names == database.joint_names


INTERRUPTED = (
    "python -m hdb_collab.{}: interrupted by {}: the nodes are stopped, {} keeps the last finished run's results"
)


def _processes_marked(marker: str) -> dict[int, str]:
    """The living processes whose environment holds ``marker`` (a demo and its children), with their command."""
    found = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if marker.encode() in Path(f"/proc/{pid}/environ").read_bytes():
                found[int(pid)] = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # gone meanwhile
            pass
    return found


def interrupt_demo(module: str, out: Path, signum: int, whole_group: bool, nodes: Sequence[str]) -> tuple[int, str]:
    """Run ``python -m hdb_collab.<module> --out <out>`` until its ``nodes`` (``hdb_collab.nodes`` modules)
    run, then send ``signum`` to its whole process group (a terminal's Ctrl-C) or to it alone. Returns its
    exit code and stderr, once it has ended; asserts that none of its node processes outlived it."""
    token = uuid.uuid4().hex
    marker = f"HDB_DEMO_TEST={token}"  # in the environment of the demo and of every child it starts
    process = subprocess.Popen(
        [sys.executable, "-m", f"hdb_collab.{module}", "--out", str(out)],
        cwd=REPO,
        env={**os.environ, "HDB_DEMO_TEST": token},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not all(
            any(f"hdb_collab.nodes.{node} " in c for c in _processes_marked(marker).values()) for node in nodes
        ):
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                pytest.fail(f"{module}: not all of {nodes} ran:\n{process.communicate()[1].decode()}")
            time.sleep(0.02)
        (os.killpg if whole_group else os.kill)(process.pid, signum)
        _, err = process.communicate(timeout=60)
        left = _processes_marked(marker)
        assert left == {}, f"processes outlived the demo: {left}"
    finally:
        for pid in _processes_marked(marker):
            os.kill(pid, signal.SIGKILL)
        process.kill()
        process.wait()
    return process.returncode, err.decode()


def test_ctrl_c_ends_the_demo_in_one_line_its_nodes_stopped_and_the_previous_results_kept(tmp_path):
    """Ctrl-C once the nodes ran was a KeyboardInterrupt traceback (exit -2, as Python re-raises it);
    SIGTERM (test_demo_handover.py) killed the demo at once and left its nodes running."""
    out = tmp_path / "out"
    out.mkdir()
    previous = _previous_run(out)
    code, err = interrupt_demo("demo", out, signal.SIGINT, True, ("recogniser", "synthesiser", "sim_robot", "record"))
    assert code == 130 and err == f"{INTERRUPTED.format('demo', 'SIGINT', out)}\n", (code, err)
    assert _contents(out) == previous  # and nothing else: no hidden staging folder either
    assert not [p for p in out.rglob(".*")]
