"""The executables start through ``hdb_collab.entry``: a Ctrl-C while they import is one line."""

import importlib.metadata
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hdb_collab import entry

CONFIG = Path(__file__).parents[1] / "config"


def test_a_ctrl_c_while_an_executable_imports_ends_it_with_one_line_and_exit_130(tmp_path, monkeypatch, capsys):
    (tmp_path / "interrupted_import.py").write_text("raise KeyboardInterrupt\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert entry.run("hdb_tool", "interrupted_import") == 130
    assert capsys.readouterr().err == "hdb_tool: interrupted while starting\n"


def test_a_module_run_through_the_entry_gets_its_arguments_and_the_same_guard(tmp_path, monkeypatch, capsys):
    """``make demo`` runs ``python -m hdb_collab.entry hdb_collab.demo``: a Ctrl-C in its imports was a traceback."""
    (tmp_path / "interrupted_import.py").write_text("raise KeyboardInterrupt\n")
    (tmp_path / "a_demo.py").write_text(
        "import sys\ndef main():\n    return len(sys.argv) if sys.argv[0] == 'a_demo' else 99\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sys, "argv", ["entry"])
    assert entry.main(["interrupted_import"]) == 130
    assert capsys.readouterr().err == "python -m interrupted_import: interrupted while starting\n"
    assert entry.main(["a_demo", "--out", "x"]) == 3


def test_an_executable_returns_what_its_main_returns(tmp_path, monkeypatch):
    (tmp_path / "a_tool.py").write_text("def main():\n    return 7\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert entry.run("a_tool", "a_tool") == 7


@pytest.mark.parametrize(
    "point", sorted(importlib.metadata.entry_points(group="console_scripts").select(module="hdb_collab.entry"))
)
def test_every_installed_executable_is_a_guarded_main(point):
    target = point.load()
    assert target.func is entry.run and target.args[0] == point.name
    assert callable(importlib.import_module(target.args[1]).main)


def test_every_executable_of_the_package_is_installed_through_the_guard():
    ours = [p for p in importlib.metadata.entry_points(group="console_scripts") if p.value.startswith("hdb_collab")]
    assert len(ours) == 8 and all(p.module == "hdb_collab.entry" for p in ours)


def test_importing_the_package_imports_nothing_heavy_until_the_core_is_used():
    """The guard can only catch a Ctrl-C in imports that happen after it: the package itself is light."""
    probe = "import sys, hdb_collab; print(sorted({'sklearn', 'numpy', 'rclpy'} & set(sys.modules)))"
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout == "[]\n"
    probe = "from hdb_collab import HierarchicalDatabase, __all__; print(HierarchicalDatabase.__name__ in __all__)"
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout == "True\n"


@pytest.mark.parametrize("module", ["builder", "recogniser", "synthesiser", "sim_robot"])
def test_a_node_prints_its_help_and_refuses_arguments_outside_ros_args(module, capsys):
    """Both had started the node on its defaults: ``hdb_recogniser --window 5`` ignored the 5."""
    node = importlib.import_module(f"hdb_collab.nodes.{module}")
    with pytest.raises(SystemExit) as stopped:
        node.main([f"hdb_{module}", "--help"])
    out = capsys.readouterr().out
    assert stopped.value.code == 0 and f"config/hdb_{module}.yaml" in out
    declared = yaml.safe_load((CONFIG / f"hdb_{module}.yaml").read_text())[f"/**/hdb_{module}"]["ros__parameters"]
    assert all(name in out.replace("\n", " ") for name in declared)  # the yaml has every one (test_config)
    with pytest.raises(SystemExit) as stopped:
        node.main([f"hdb_{module}", "--window", "5", "--ros-args", "-p", "x:=1"])
    assert stopped.value.code == 2 and "unrecognized arguments: --window 5" in capsys.readouterr().err
