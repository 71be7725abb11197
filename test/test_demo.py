"""``make demo``'s command line and summary, without running the pipeline (test/nodes/test_pipeline.py runs it)."""

from pathlib import Path

from hdb_collab import demo
from hdb_collab.demo import PipelineResult, accounting_lines
from hdb_collab.live.accounting import recogniser_counts, recogniser_line, synthesiser_counts, synthesiser_line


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
        synthesiser=synthesiser_counts(synthesiser_line(1070, 1066, 0, 3, 0, 1, 0)),
        method=method,
        method_options=list(options),
    )


def test_the_demo_summary_says_what_became_of_every_update_and_path():
    summary = "\n".join(accounting_lines(_result()))
    assert "1069 updates answered, 8 superseded by a newer pose" in summary
    assert "0 failed, 2 unsent at shutdown, 2 lost; 5 poses dropped by a full queue (oldest first)" in summary
    assert "1070 paths -> 1066 trajectories, 3 paths superseded by a newer one" in summary
    assert "1 too old (max_path_age), 0 malformed" in summary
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
