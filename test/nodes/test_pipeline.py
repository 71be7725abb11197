"""End to end as in ``make demo``, for both committed pairs: builder, recogniser, synthesiser, sim robot."""

import re

import pytest

from hdb_collab.demo import run_pipeline
from test.nodes.conftest import BAGS


# The MSE bound needs the 2-core machine to keep up with a 170-270 Hz stream; a run starved by other
# load (latency p99 over 100 ms) can miss it, so such a run is tried once more.
@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize("pair", ["GShape_JShape", "Trapezoid_Worm"])
def test_the_live_pipeline_follows_the_left_out_demonstration(pair, domain, tmp_path):
    result, run = run_pipeline(BAGS / pair, 6, tmp_path, domain)
    log = (tmp_path / "logs" / "hdb_recogniser.log").read_text()
    updates, published = map(int, re.search(r"(\d+) window updates, (\d+) paths published", log).groups())
    # Every window update of the recogniser gave a path, and every path a trajectory.
    assert updates == published == result.paths
    assert result.missing_trajectories == 0 and result.trajectories == result.paths
    # Poses come best effort (sensor-data QoS): a lost pose is no window update; hardly any are lost.
    assert result.paths >= 0.97 * result.window_updates
    assert result.invalid == []  # joint_trajectory_controller accepts every trajectory
    # The executed movement is as close to the true one as the same loop run offline, within 2x.
    assert result.live_mse <= 2.0 * result.offline_mse, result
    assert len(run.executed(int(run.pose_stamps[0]), int(run.pose_stamps[-1]))) > 100
    assert (tmp_path / "demo.png").stat().st_size > 10_000
