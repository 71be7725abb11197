"""hdb_make_bags: the bags appear complete or not at all, and its command line fails in one line."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hdb_collab.bags import BagError, bag_folders, read_demonstration, write_demonstration_bag
from hdb_collab.core.stop_signals import Interrupted
from hdb_collab.nodes import make_bags as mb

PAIR = "GShape:JShape"  # 7 bags in a fraction of a second


def _main(*argv: str) -> int:
    return mb.main(["hdb_make_bags", *argv])


def _tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (hidden ones too) and a digest of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
    }


def _written_since(folder: Path, name: str, since: float) -> bool:
    """A file ``name`` somewhere under ``folder`` modified at ``since`` or later (while another process writes)."""
    for root, _, files in os.walk(folder):  # os.walk passes over folders removed meanwhile, rglob raised
        try:
            if name in files and os.stat(os.path.join(root, name)).st_mtime >= since:
                return True
        except FileNotFoundError:
            pass
    return False


def _one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize(
    "start, reason",
    [
        ("-5", "--start -5"),  # before the epoch: the MCAP writer's uint64 raised OverflowError
        # The first stamp fits a header's int32 seconds, the 7th demonstration's (600 s on) does not.
        (str(2**31 - 10), "--start 2147483638"),
        (str(2**64), "--start 18446744073709551616"),  # past the uint64 nanoseconds of the MCAP log time
    ],
)
def test_a_start_the_bags_cannot_hold_is_a_usage_error_before_anything_is_written(start, reason, tmp_path, capsys):
    out = tmp_path / "bags"
    with pytest.raises(SystemExit) as stopped:
        _main("--pair", PAIR, "--out", str(out), "--start", start)
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and reason in err, err
    assert not out.exists()


def test_the_latest_start_that_fits_is_accepted_and_one_more_second_is_not(tmp_path, capsys):
    sets = [(PAIR, mb.load_pair(PAIR))]
    latest = mb.latest_start(sets)
    mb.check_start(latest, sets)
    with pytest.raises(ValueError, match=f"from 0 to {latest}"):
        mb.check_start(latest + 1, sets)
    assert _main("--pair", PAIR, "--out", str(tmp_path), "--start", str(latest)) == 0
    last = read_demonstration(tmp_path / "GShape_JShape" / "demo_6").stamps[-1]
    assert last <= (2**31 - 1) * mb.NS + mb.NS - 1  # a header stamp's int32 seconds, nanoseconds below 1e9


@pytest.mark.parametrize(
    "failure, code",
    [
        (Interrupted(signal.SIGINT), 130),  # what Ctrl-C raises there: one line, exit 130
        (BagError("bag demo_3: no space left"), 1),
        (OSError(28, "No space left on device"), 1),
    ],
    ids=["interrupt", "bag-error", "os-error"],
)
def test_a_run_that_fails_while_writing_leaves_the_bags_it_would_replace_untouched(
    failure, code, monkeypatch, tmp_path, capsys
):
    """--force removed the old bags before writing anything; a failure left demo_0..demo_3, the
    last with an MCAP file and no metadata, and a later run refused the folder as existing."""
    assert _main("--pair", PAIR, "--out", str(tmp_path)) == 0
    before = _tree(tmp_path)
    capsys.readouterr()
    real, written = mb.write_demonstration_bag, []

    def write(path, demo, start_ns):
        if len(written) == 3:
            Path(path).mkdir()
            (Path(path) / f"{Path(path).name}.mcap").write_bytes(b"\x89MCAP0\r\n")  # as a killed writer leaves it
            raise failure
        written.append(path)
        return real(path, demo, start_ns)

    monkeypatch.setattr(mb, "write_demonstration_bag", write)
    assert _main("--pair", PAIR, "--out", str(tmp_path), "--force") == code
    assert len(written) == 3
    _one_line(capsys.readouterr().err)
    assert _tree(tmp_path) == before  # the old bags as they were, no temporary folder left beside them
    assert sorted(p.name for p in tmp_path.iterdir()) == ["GShape_JShape"]
    # Without the old bags, a failed run leaves nothing, so the next run needs no --force.
    fresh = tmp_path / "fresh"
    written.clear()
    assert _main("--pair", PAIR, "--out", str(fresh)) == code
    capsys.readouterr()
    assert not fresh.exists()
    monkeypatch.setattr(mb, "write_demonstration_bag", real)
    assert _main("--pair", PAIR, "--out", str(fresh)) == 0
    assert len(bag_folders([fresh / "GShape_JShape"])) == 7


def test_force_replaces_the_old_bags_once_the_new_ones_are_complete(tmp_path, capsys):
    assert _main("--pair", PAIR, "--out", str(tmp_path)) == 0
    (tmp_path / "GShape_JShape" / "demo_9").mkdir()  # not one of the new bags: replaced with the rest
    assert _main("--pair", PAIR, "--out", str(tmp_path)) == 1
    assert "exists; pass --force to replace it" in _one_line(capsys.readouterr().err)
    assert _main("--pair", PAIR, "--out", str(tmp_path), "--force", "--start", "1800000000") == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["GShape_JShape"]
    bags = bag_folders([tmp_path / "GShape_JShape"])
    assert [b.name for b in bags] == [f"demo_{i}" for i in range(7)]
    assert read_demonstration(bags[0]).stamps[0] == 1_800_000_000 * mb.NS


def test_an_out_that_cannot_hold_bags_is_one_line(tmp_path, capsys):
    """A regular file, or a folder under one (the machine runs as root: nothing else is unwritable)."""
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder\n")
    for out in (a_file, a_file / "sub"):
        try:
            code = _main("--pair", PAIR, "--out", str(out))
        except SystemExit as stopped:
            code = stopped.code
        assert code in (1, 2), out
        assert str(a_file) in _one_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_sigint_while_the_bags_are_written_ends_in_one_line_and_leaves_the_old_bags(tmp_path):
    """The review's repro: SIGINT 1.9 s into ``--force`` on the handover family gave a traceback and
    left 4 of its 24 bags, the old ones and handover.json gone."""
    assert _main("--pair", "handover:chest", "--out", str(tmp_path)) == 0
    before = _tree(tmp_path)
    started = time.time()
    child = subprocess.Popen(
        [sys.executable, "-m", "hdb_collab.nodes.make_bags", "--pair", "handover:chest", "--out", str(tmp_path)]
        + ["--force"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not _written_since(tmp_path, "demo_01.mcap", started):  # writing has begun
            assert child.poll() is None and time.monotonic() < deadline, child.communicate()
            time.sleep(0.01)
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 130, err
    assert "interrupted" in _one_line(err)
    assert _tree(tmp_path) == before
    assert sorted(os.listdir(tmp_path / "handover")) == ["chest"]


@pytest.mark.parametrize("start_ns", [-1, mb.MAX_STAMP_NS, 2**64])
def test_a_bag_whose_stamps_do_not_fit_is_refused_before_it_is_begun(start_ns, tmp_path):
    """The writer's OverflowError (a negative or too large stamp) left a 43-byte MCAP file and no metadata."""
    demo = mb.load_pair(PAIR)[0]
    with pytest.raises(BagError, match="do not fit a message header"):
        write_demonstration_bag(tmp_path / "bag", demo, start_ns)
    assert not (tmp_path / "bag").exists()
