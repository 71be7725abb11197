"""The <name>_no_human ablations: the same methods, blind to the person, driven by elapsed time."""

import numpy as np
import pytest

from hdb_collab.core import DatabaseConfig
from hdb_collab.core.ablations import ElapsedTimeHDB
from hdb_collab.core.methods import METHODS, make_method

PERSON_BLIND = {"mean"}  # methods that never read the human input
# Blind to the person, a mixture has no likelihood to choose its task by: its ablation is ip_no_human.
ABLATED_ELSEWHERE = {"ip_mixture"}


def test_every_method_reading_the_person_has_its_ablation():
    for name in METHODS:
        if not name.endswith("_no_human") and name not in PERSON_BLIND | ABLATED_ELSEWHERE:
            assert f"{name}_no_human" in METHODS, name


@pytest.mark.parametrize("name", [n for n in METHODS if n.endswith("_no_human")])
def test_an_ablation_answers_the_same_whatever_the_person_does(name, demos):
    method = make_method(name).fit(demos[1:])
    test = demos[0]
    answers = []
    for human in (test.human, np.zeros_like(test.human), demos[1].human[: len(test)]):
        method.reset()
        for state in human[:70]:
            method.observe(state)
        answers.append(method.predict(test.robot[69]).robot_path)
    for other in answers[1:]:
        np.testing.assert_array_equal(other.points, answers[0].points)
        np.testing.assert_array_equal(other.times, answers[0].times)


def test_hdb_no_human_builds_its_tree_on_elapsed_time(demos):
    method = ElapsedTimeHDB(database=DatabaseConfig(min_node_size=10, max_levels=6)).fit(demos)
    assert method.db.human_axes == ("t",)
    period = demos[0].period
    np.testing.assert_array_equal(method.db.human[:, 1], 1.0)  # the clock's rate, exactly: no noise to scale up
    np.testing.assert_array_equal(method.db.scaler.scale[1], 1.0)
    k = 60
    for state in np.random.default_rng(0).normal(size=(k, 4)) * 1e3:
        method.observe(state)  # the person's states are only checked, never read
    prediction = method.predict(demos[0].robot[k - 1])
    assert prediction.human_path is None
    # The path starts at the node of the current time: the robot at about that time in every demo.
    level = method.db.levels[prediction.info["level"] - 1]
    node = prediction.info["sequence"][-1]
    times = method.db.human[level.labels == node, 0]
    assert times.min() - 4 * period <= (k - 1) * period <= times.max() + 4 * period


def test_ip_no_human_uses_the_prior_and_the_clock(demos):
    method = make_method("ip_no_human").fit(demos)
    for state in demos[0].human[:50]:
        method.observe(state)
    phase, duration = method.phase()
    mean_duration = np.mean([d.duration for d in demos])
    assert duration == pytest.approx(mean_duration)
    assert phase == pytest.approx(49 * demos[0].period / mean_duration)
    np.testing.assert_array_equal(method.condition(duration), method.mean)
    for state in demos[0].human[50:] + 10:
        method.observe(state)
    for _ in range(100):
        method.observe(demos[0].human[-1])
    assert method.phase()[0] == 1.0


def test_hdb_no_human_refuses_a_database_of_human_states(demos):
    """``use(db)`` on a model of human states raised AttributeError at the first observation."""
    db = make_method("hdb").fit(demos).db
    with pytest.raises(ValueError, match=r"hdb_no_human builds its own database on elapsed time.*\['x', 'y'\]"):
        make_method("hdb_no_human").use(db)
