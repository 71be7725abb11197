"""hdb_builder refuses an output it cannot write before it reads a bag, naming what is wrong."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from hdb_collab.live.processes import node_command
from test.nodes.conftest import BAGS


def unwritable_folder(tmp_path: Path) -> Path:
    """A folder nobody may create a file in: a read-only one, or for root (who may write anywhere
    the mode forbids) one of sysfs, which takes no new files."""
    if os.geteuid() != 0:
        folder = tmp_path / "read_only"
        folder.mkdir()
        folder.chmod(0o555)
        return folder
    folder = Path("/sys/kernel")
    try:
        tempfile.NamedTemporaryFile(dir=folder).close()
    except OSError:
        return folder
    pytest.skip("no folder here refuses root a new file")


def test_an_output_the_builder_cannot_write_is_refused_before_the_build(group, tmp_path):
    """A folder as output was built, then refused as "[Errno 21] Is a directory ...: the previous model
    is left as it was"; an unwritable folder was found only after the build; a file as the folder was
    called a folder that does not exist."""
    (tmp_path / "folder").mkdir()
    (tmp_path / "afile").write_text("")
    unwritable = unwritable_folder(tmp_path)
    cases = {
        "a folder": (tmp_path / "folder", f"cannot write {tmp_path / 'folder'}: it is a folder, not a model file"),
        "a file as its folder": (
            tmp_path / "afile" / "x.hdb",
            f"cannot write {tmp_path / 'afile' / 'x.hdb'}: {tmp_path / 'afile'} is a file, not a folder",
        ),
        "a file deeper": (
            tmp_path / "afile" / "sub" / "x.hdb",
            f"cannot write {tmp_path / 'afile' / 'sub' / 'x.hdb'}: {tmp_path / 'afile'} is a file, not a folder",
        ),
        "no folder": (
            tmp_path / "none" / "x.hdb",
            f"cannot write {tmp_path / 'none' / 'x.hdb'}: folder {tmp_path / 'none'} does not exist",
        ),
        "an unwritable folder": (unwritable / "x.hdb", f"cannot write {unwritable / 'x.hdb'}: folder {unwritable} "),
    }
    bags = BAGS / "GShape_JShape"
    for k, (output, _) in enumerate(cases.values()):
        arguments = ["-p", f"demonstrations:=[{bags}]", "-p", f"output:={output}", "-p", "max_levels:=4"]
        group.start(f"b{k}", node_command("builder", "--ros-args", *arguments))
    for k, (name, (_, reason)) in enumerate(cases.items()):
        code = group.children[f"b{k}"].wait(120)
        log = group.log(f"b{k}", 40)
        assert code == 1, f"{name}: exit {code}\n{log}"
        assert reason in log, f"{name}:\n{log}"
        assert "demonstrations, " not in log and "bad bag" not in log, f"{name}: built first\n{log}"
        assert "previous model" not in log and "Traceback" not in log, f"{name}:\n{log}"
    assert sorted(p.name for p in (tmp_path / "folder").iterdir()) == []  # no probe or temporary file left
