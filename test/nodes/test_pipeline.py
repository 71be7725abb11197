"""End to end as in ``make demo``, for both committed pairs: builder, recogniser, synthesiser, sim robot."""

import pytest

from hdb_collab.demo import run_pipeline
from hdb_collab.live.accounting import unaccounted
from test.nodes.conftest import BAGS


# The MSE bound needs the 2-core machine to keep up with a 170-270 Hz stream. The faithful HDB's
# closed loop on Trapezoid:Worm is sensitive to delay (offline, answers arriving three times the
# measured latency late: MSE 3.1 -> 9.5), and a busy machine adds delay for a minute at a time
# (a clean-clone run missed it twice in a row at 9.0), so a run is tried up to three times.
@pytest.mark.flaky(reruns=2)
@pytest.mark.parametrize("pair", ["GShape_JShape", "Trapezoid_Worm"])
def test_the_live_pipeline_follows_the_left_out_demonstration(pair, domain, tmp_path):
    result, run = run_pipeline(BAGS / pair, 6, tmp_path, domain)
    recogniser, synthesiser = result.recogniser, result.synthesiser  # their closing lines, from their logs
    # Every window update of the recogniser gave a path, or was superseded by a newer one when the
    # recogniser fell behind (newest wins); every path gave a trajectory or was superseded likewise.
    assert unaccounted(recogniser) == recogniser["withheld"] + recogniser["failed"] == 0, recogniser
    assert recogniser["published"] == result.paths
    assert synthesiser["rejected"] == synthesiser["no_start"] == 0, synthesiser
    assert result.missing_trajectories == synthesiser["superseded"] and synthesiser["published"] == result.trajectories
    # Poses come best effort (sensor-data QoS): a lost pose is no window update; hardly any are lost.
    assert result.paths + recogniser["superseded"] >= 0.97 * result.window_updates
    assert result.invalid == []  # joint_trajectory_controller accepts every trajectory
    # The executed movement is as close to the true one as the same loop run offline, within 2x.
    assert result.live_mse <= 2.0 * result.offline_mse, result
    assert len(run.executed(int(run.pose_stamps[0]), int(run.pose_stamps[-1]))) > 100
    assert (tmp_path / "demo.png").stat().st_size > 10_000
