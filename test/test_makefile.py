"""The Makefile refuses a Python other than 3.11 before it makes a venv or pins a package."""

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


@pytest.fixture
def python_3_12(tmp_path) -> Path:
    """A stand-in interpreter: what the version check runs exits 1, ``--version`` says 3.12."""
    fake = tmp_path / "python3.12"
    fake.write_text('#!/bin/sh\n[ "$1" = --version ] && echo "Python 3.12.1" && exit 0\nexit 1\n')
    fake.chmod(0o755)
    return fake


@pytest.mark.parametrize("target", ["lock", "venv"])
def test_another_python_is_refused_at_once(target, python_3_12, tmp_path):
    """``make lock`` had run ``python3 -m venv`` whatever ``PYTHON`` said, and pinned its packages."""
    venv = tmp_path / "venv"
    goal = "lock" if target == "lock" else f"{venv}/.installed"
    pins = (ROOT / "constraints.txt").read_bytes()
    done = subprocess.run(
        ["make", "-C", str(ROOT), f"PYTHON={python_3_12}", f"VENV={venv}", goal],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode != 0
    said = "hdb_collab needs Python 3.11 (the ROS 2 Jazzy wheels hold CPython 3.11 modules);"
    assert f"{said} {python_3_12} is Python 3.12.1" in done.stderr
    assert not venv.exists() and (ROOT / "constraints.txt").read_bytes() == pins


@pytest.mark.parametrize("target, module", [("demo", "hdb_collab.demo"), ("demo-handover", "hdb_collab.demo_handover")])
def test_the_demos_take_their_options_in_args(target, module):
    """The README's ``make demo ARGS='--method hdb_track'``: the options reach the demo, through the
    import guard (``python -m hdb_collab.demo`` run directly gave a traceback on a Ctrl-C while importing)."""
    done = subprocess.run(
        ["make", "-C", str(ROOT), "-n", target, "ARGS=--method hdb_track --option blend_tasks=1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    command = f".venv/bin/python -m hdb_collab.entry {module} --method hdb_track --option blend_tasks=1"
    assert command in done.stdout.splitlines(), done.stdout
