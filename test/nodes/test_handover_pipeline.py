"""The handover bags through the real nodes (as ``make demo-handover``, hdb_track): 3-D poses in, six joints out."""

import pytest

from hdb_collab.demo_handover import run_handover
from hdb_collab.live.accounting import unaccounted
from test.nodes.conftest import BAGS


# As the LASA pipeline test: a run starved by other load can miss the MSE bound, so it is tried once more.
# A model of two tasks: the recogniser must say which one each unseen handover is.
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize("family", ["chest", "shelf"])
def test_an_unseen_handover_runs_through_builder_recogniser_synthesiser_and_robot(family, domain, tmp_path):
    families = tmp_path / "bags"
    families.mkdir()
    for task in ("chest", "shelf"):
        (families / task).symlink_to(BAGS / "handover" / task)
    live, summary = run_handover(families, family, "hdb_track", tmp_path / "out", domain)
    result = live.result
    counts = result.recogniser  # its closing line, read back from its log
    assert summary["training_bags"] == 48 and live.db.human_axes == ("x", "y", "z")
    assert len(live.db.joint_names) == 6 and live.executed.shape[1] == 6
    # Every update answered or superseded by a newer one (newest wins), every answer recorded.
    assert unaccounted(counts) == counts["withheld"] + counts["failed"] == 0, counts
    assert counts["published"] == result.paths
    assert result.paths + counts["superseded"] >= 0.97 * result.window_updates
    assert result.invalid == []
    # The task is announced on hdb/task as it is recognised; by the end it is the one shown.
    assert result.tasks_announced and result.tasks_announced[-1] == family, result.tasks_announced
    assert result.live_mse <= 2.0 * result.offline_mse, result
    # The tool ends where the same loop run offline puts it.
    assert abs(summary["live_final_tool_error_m"] - summary["offline_final_tool_error_m"]) < 0.02, summary
    assert (tmp_path / "out" / "handover.png").stat().st_size > 10_000
