"""How the evaluation commands end when they cannot do what was asked: one line, an exit code, no
traceback, and never a whole evaluation run for results that cannot be written."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hdb_collab.core import atomic
from hdb_collab.evaluation import cli, report
from hdb_collab.evaluation.cli import main

ROOT = Path(__file__).resolve().parents[2]
QUICK = ["--pairs", "GShape:JShape", "--conditions", "50", "--methods", "mean"]


def no_fold(*args, **kwargs):
    raise AssertionError("a fold ran although --out cannot be written")


def test_an_out_folder_that_cannot_be_written_is_refused_before_any_fold_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cli, "evaluate", no_fold)
    a_file = tmp_path / "results"
    a_file.write_text("")
    for out in (a_file, a_file / "sub"):
        reason = f"{a_file} is a file, not a folder"
        with pytest.raises(SystemExit) as stop:
            main([*QUICK, "--out", str(out)])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and f"hdb_evaluate: error: --out {out}: " in err and reason in err, err
        assert "Traceback" not in err

    def refuse(*args, **kwargs):  # what a folder of mode 555 does to a user without CAP_DAC_OVERRIDE
        raise PermissionError(13, "Permission denied", str(kwargs.get("dir")))

    monkeypatch.setattr(atomic.tempfile, "NamedTemporaryFile", refuse)
    out = tmp_path / "new" / "out"
    with pytest.raises(SystemExit) as stop:
        main([*QUICK, "--out", str(out)])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and f"--out {out}: folder {out} takes no new file (Permission denied)" in err, err
    assert not (tmp_path / "new").exists()  # the folders made for the check are taken away again


def proc_stat(pid: int) -> tuple[str, int, int] | None:
    """A process's state, parent and process group from /proc, or None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    state, parent, group = text[text.rindex(")") + 2 :].split()[:3]
    return state, int(parent), int(group)


def living(pids) -> list[int]:
    return [pid for pid in pids if (stat := proc_stat(pid)) is not None and stat[0] != "Z"]


def all_pids() -> list[int]:
    return [int(name) for name in os.listdir("/proc") if name.isdigit()]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads processes from /proc")
@pytest.mark.parametrize(("signum", "whole_group"), [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_a_stop_signal_ends_a_parallel_evaluation_at_once_and_leaves_no_worker(tmp_path, signum, whole_group):
    """Ctrl-C (SIGINT to the whole process group) or SIGTERM to the command: one line, 128 + the signal,
    in a few seconds. Before, a KeyboardInterrupt traceback, and the pool ran every fold left (once hung)."""
    out = tmp_path / "out"
    command = [sys.executable, "-m", "hdb_collab.evaluation", "--pairs", "GShape:JShape", "Leaf_1:Leaf_2"]
    command += ["Trapezoid:Worm", "--methods", "hdb_track", "--protocol", "closed_loop", "--jobs", "2"]
    process = subprocess.Popen(
        [*command, "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    chunks: list[bytes] = []
    started = threading.Event()

    def read_stderr() -> None:
        while chunk := os.read(process.stderr.fileno(), 4096):
            chunks.append(chunk)
            if b" 1/21 " in b"".join(chunks):  # a fold is done: the workers are running folds
                started.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    workers: list[int] = []
    try:
        assert started.wait(60), b"".join(chunks).decode()
        workers = [pid for pid in all_pids() if (stat := proc_stat(pid)) and stat[1] == process.pid]
        assert len(living(workers)) == 2, workers
        sent = time.monotonic()
        (os.killpg if whole_group else os.kill)(process.pid, signum)
        code = process.wait(timeout=30)
        elapsed = time.monotonic() - sent
    finally:
        group = living(pid for pid in all_pids() if (stat := proc_stat(pid)) and stat[2] == process.pid)
        if group:  # a failed run's processes must not outlive the test
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    reader.join(5)
    err = b"".join(chunks).decode()
    assert code == 128 + signum and elapsed < 10, (code, elapsed, err)
    assert "Traceback" not in err, err
    name = signal.Signals(signum).name
    assert err.rstrip().splitlines()[-1] == f"hdb_evaluate: evaluation interrupted by {name}: nothing written", err
    assert group == [], f"processes {group} (workers {workers}) outlived the evaluation"
    assert not out.exists()  # made only to check it could be written: taken away again


def test_report_names_a_file_it_cannot_read_and_gives_its_usage_without_arguments(tmp_path, capsys):
    not_json, not_results = tmp_path / "not.json", tmp_path / "other.json"
    not_json.write_text("results\n")
    not_results.write_text('{"runs": []}\n')
    for path, reason in (
        (tmp_path / "missing.json", "No such file or directory"),
        (tmp_path, "Is a directory"),
        (not_json, "not JSON"),
        (not_results, "not a results.json of hdb_evaluate"),
    ):
        with pytest.raises(SystemExit) as stop:
            report.main([str(path)])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and f"error: {path}: " in err and reason in err, err
        assert "Traceback" not in err
    document = tmp_path / "README.md"
    document.write_text("<!-- results: missing.json -->\n<!-- /results -->\n")
    for path, reason in ((tmp_path / "missing.md", "No such file or directory"), (document, "missing.json")):
        with pytest.raises(SystemExit) as stop:
            report.main(["--readme", str(path)])
        err = capsys.readouterr().err
        assert stop.value.code == 2 and f"error: {path}: " in err and reason in err, err
    with pytest.raises(SystemExit) as stop:
        report.main([])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith("usage: ") and "give one or more results.json" in err, err
