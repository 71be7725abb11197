"""``make demo-handover``'s unseen bag, command line and stop signals, without running the whole
pipeline (test/nodes/test_handover_pipeline.py runs it)."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

from hdb_collab import demo, demo_handover
from hdb_collab.bags import read_demonstration
from hdb_collab.live.processes import ProcessError
from test.test_demo import INTERRUPTED, interrupt_demo

REPO = Path(__file__).parents[1]
HANDOVER = REPO / "bags" / "handover"
SEED = demo_handover.UNSEEN_SEED
# Where the unseen chest handover's bag is kept (per seed: test_demo.py, one seed's bag replayed for another).
UNSEEN_BAG = Path("unseen", f"seed_{SEED}", "handover_chest_0")


class _Stop(Exception):
    pass


def _replaying(monkeypatch) -> list[np.ndarray]:
    """``run_live`` replaced by reading the unseen bag it is given, then stopping."""
    replayed = []

    def run_live(training, test_bag, out, domain, **options):
        replayed.append(read_demonstration(test_bag, human_axes=("x", "y", "z")).human)
        raise _Stop

    monkeypatch.setattr(demo_handover, "run_live", run_live)
    return replayed


def _run(out: Path) -> None:
    with pytest.raises(_Stop):
        demo_handover.run_handover(HANDOVER, "chest", "hdb_track", out, 0, SEED)


def test_an_interrupted_unseen_bag_is_never_taken_for_a_finished_one(monkeypatch, tmp_path):
    """SIGINT while the unseen bag was written left its MCAP file without metadata where the bag
    belongs; it was written only if missing, so every later run failed reading it."""
    replayed = _replaying(monkeypatch)
    real = demo_handover.write_demonstration_bag

    def interrupted(path, demo, start_ns):
        Path(path).mkdir(parents=True)
        (Path(path) / f"{Path(path).name}.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(35))  # 43 bytes, as left
        raise KeyboardInterrupt

    monkeypatch.setattr(demo_handover, "write_demonstration_bag", interrupted)
    with pytest.raises(KeyboardInterrupt):
        demo_handover.run_handover(HANDOVER, "chest", "hdb_track", tmp_path, 0, SEED)
    assert not (tmp_path / UNSEEN_BAG).exists()
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]  # nor any temporary folder's file
    monkeypatch.setattr(demo_handover, "write_demonstration_bag", real)
    _run(tmp_path)
    want = demo_handover.unseen_demonstration("chest", SEED).demonstration
    np.testing.assert_allclose(replayed[0], want.human_positions, atol=1e-6)


def test_an_incomplete_unseen_bag_left_by_an_earlier_run_is_written_again(monkeypatch, tmp_path):
    replayed = _replaying(monkeypatch)
    left = tmp_path / UNSEEN_BAG
    left.mkdir(parents=True)
    (left / f"{left.name}.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(35))
    _run(tmp_path)
    assert (left / "metadata.yaml").is_file()
    assert len(replayed[0]) == len(demo_handover.unseen_demonstration("chest", SEED).demonstration)


def _usage_error(argv: list[str], capsys) -> str:
    """The one error line ``main(argv)`` exits with (status 2, argparse's usage above it)."""
    with pytest.raises(SystemExit) as stopped:
        demo_handover.main(argv)
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert err.startswith("usage: python -m hdb_collab.demo_handover "), err
    (line,) = [line for line in err.splitlines() if "error:" in line]
    return line


class _Domain:
    def __enter__(self) -> int:
        return 0

    def __exit__(self, *exc: object) -> None:
        return None


def test_the_handover_demo_says_in_one_line_what_is_wrong_with_its_command_line(monkeypatch, capsys, tmp_path):
    """Each was a traceback: FileNotFoundError, numpy's ValueError, the builder's ProcessError."""

    def run_live(*arguments, **options):
        raise AssertionError("the pipeline was started")

    monkeypatch.setattr(demo_handover, "run_live", run_live)
    monkeypatch.setattr(demo, "ros_domain", _Domain)  # run_demo's
    empty, a_file, elsewhere = tmp_path / "empty", tmp_path / "a_file", tmp_path / "elsewhere"
    empty.mkdir()
    elsewhere.mkdir()
    a_file.write_text("not a folder\n")
    out = ["--out", str(tmp_path / "out")]
    bags = ["--bags", str(HANDOVER)]
    for argv, reason in (
        (["--bags", "/nonexistent", *out], "--bags: /nonexistent does not exist"),
        (["--seed", "-1", *bags, *out], "--seed -1"),
        (["--bags", str(empty), *out], f"--bags: {empty} is neither a bag folder"),
        ([*bags, "--out", str(a_file / "sub")], f"--out {a_file / 'sub'}"),
        ([*bags, "--out", str(a_file)], f"--out {a_file}"),
    ):
        assert reason in _usage_error(argv, capsys), argv
    monkeypatch.chdir(elsewhere)  # no bags/handover here, and no --bags
    assert "run from the repository's root or give --bags" in _usage_error(out, capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "elsewhere", "empty"]
    assert not any(elsewhere.iterdir())


def test_a_node_that_fails_is_one_line_naming_it_and_its_last_error(monkeypatch, capsys, tmp_path):
    log = (
        "[INFO] [1.0] [hdb_builder]: reading 0 bags\n"
        "Traceback (most recent call last):\n"
        '  File "builder.py", line 1, in <module>\n'
        "hdb_collab.bags.BagError: no demonstration bags given\n"
    )

    def run_handover(*arguments, **options):
        raise ProcessError(f"hdb_builder exited with 1:\n{log}")

    monkeypatch.setattr(demo_handover, "run_handover", run_handover)
    monkeypatch.setattr(demo, "ros_domain", _Domain)  # run_demo's
    line = _usage_error(["--bags", str(HANDOVER), "--out", str(tmp_path)], capsys)
    assert line.endswith("error: hdb_builder exited with 1: hdb_collab.bags.BagError: no demonstration bags given")


def test_sigterm_while_building_ends_the_handover_demo_in_one_line_and_stops_the_builder(tmp_path):
    """SIGTERM killed the demo at once (exit -15): its builder ran on, its hidden folder stayed in --out."""
    out = tmp_path / "out"
    previous = {"handover.json": '{"live_mse": 1.0}\n', "handover.png": "png", "model.hdb": "model"}
    previous["run/metadata.yaml"] = "bag"
    for name, text in previous.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
    code, err = interrupt_demo("demo_handover", out, signal.SIGTERM, False, ("builder",))
    assert code == 143 and err == f"{INTERRUPTED.format('demo_handover', 'SIGTERM', out)}\n", (code, err)
    assert {name: (out / name).read_text() for name in previous} == previous
    assert not [p for p in out.rglob(".*")]  # no hidden staging folder, of the model or of the unseen bag
