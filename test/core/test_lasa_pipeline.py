"""The core on real LASA data: build, stream a left-out demo, synthesise, compare."""

import numpy as np
import pytest

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, Recogniser, synthesise
from hdb_collab.core.metrics import arc_length_mse
from hdb_collab.datasets import load_pair


@pytest.fixture(scope="module")
def pair():
    demos = load_pair("GShape:JShape")
    return HierarchicalDatabase(DatabaseConfig()).fit(demos[:6]), demos[6]


@pytest.mark.parametrize("fraction", [0.25, 0.5, 0.75])
def test_answers_beat_standing_still_and_end_near_the_true_goal(pair, fraction):
    db, test = pair
    rec = Recogniser(db)
    k = int(fraction * (len(test) - 1))
    for state in test.human[: k + 1]:
        rec.observe(state)
    result = rec.recognise()
    trajectory = synthesise(result.robot_path, test.robot_positions[k], db.t_D)
    truth = test.robot_positions[k:]
    stay = np.repeat(truth[:1], 2, axis=0)
    assert arc_length_mse(trajectory.positions, truth) < 0.5 * arc_length_mse(stay, truth)
    span = np.ptp(test.robot_positions, axis=0).max()
    assert np.linalg.norm(trajectory.positions[-1] - truth[-1]) < 0.15 * span
