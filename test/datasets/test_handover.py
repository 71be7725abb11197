"""The 3-D handover data set: deterministic, continuous joints within limits, the tool meets the hand."""

import numpy as np
import pytest

from hdb_collab.core.demonstrations import DemonstrationError, check_consistent
from hdb_collab.datasets import HANDOVER_SPECS, load_handover, load_pair
from hdb_collab.datasets.handover import FAMILIES, HandoverConfig, check_joints, generate, generated

CONFIG = HandoverConfig()
ROBOT = CONFIG.robot()


@pytest.fixture(scope="module")
def dataset():
    return generated()


def test_generation_is_deterministic_for_a_seed():
    small = HandoverConfig(demos_per_family=3)
    first, again, other = generate(small, seed=4), generate(small, seed=4), generate(small, seed=5)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.demonstration.human, b.demonstration.human)
        np.testing.assert_array_equal(a.demonstration.robot, b.demonstration.robot)
        np.testing.assert_array_equal(a.handover_point, b.handover_point)
    assert not np.allclose(first[0].handover_point, other[0].handover_point)


def test_three_families_of_at_least_20_demonstrations(dataset):
    families = [d.family for d in dataset]
    assert [f.name for f in FAMILIES] == ["chest", "bin", "shelf"]
    assert all(families.count(f.name) >= 20 for f in FAMILIES)
    check_consistent([d.demonstration for d in dataset])
    for family in FAMILIES:  # each handover point lies in its family's box
        points = np.array([d.handover_point for d in dataset if d.family == family.name])
        assert np.all(points >= family.low) and np.all(points <= family.high)


def test_joints_are_continuous_within_limits_and_on_one_ik_branch(dataset):
    for demo in dataset:
        q = demo.demonstration.robot_positions
        assert np.all(q >= ROBOT.lower) and np.all(q <= ROBOT.upper), demo.demonstration.name
        steps = np.abs(np.diff(q, axis=0))
        assert steps.max() <= CONFIG.joint_speed_cap * CONFIG.period * 1.001, demo.demonstration.name
        # No branch flip: elbow and wrist keep their sign and stay off their singularities.
        assert np.all(q[:, 2] > 0.05) and np.all(np.sin(q[:, 4]) > 0.05), demo.demonstration.name
        wrist = ROBOT.frames(q)[:, 5, :2, 3]
        assert np.all(np.hypot(*wrist.T) > ROBOT.d[3] + 0.05)
        np.testing.assert_allclose(q[0], CONFIG.home, atol=1e-9)  # every movement starts at home


def test_the_tool_meets_the_hand_at_the_handover_point_shortly_after_it_arrives(dataset):
    for demo in dataset:
        q, times = demo.demonstration.robot_positions, np.arange(len(demo.demonstration)) * CONFIG.period
        tool = ROBOT.tool_position(q)
        np.testing.assert_allclose(tool, demo.tool, atol=1e-6)  # forward kinematics of the IK solution
        arrived = times >= demo.robot_arrival
        assert arrived[-1] and times[-1] - demo.robot_arrival >= CONFIG.hold - CONFIG.period
        np.testing.assert_allclose(tool[arrived] - demo.handover_point, 0.0, atol=1e-6)
        assert np.linalg.norm(tool[~arrived][0] - demo.handover_point) > 0.1  # it came from afar
        assert 0.0 < demo.robot_arrival - demo.hand_arrival < 1.0
        # The hand rests, reaches the point, holds; the tracker adds noise around it.
        hand = demo.hand
        np.testing.assert_allclose(hand[times >= demo.hand_arrival] - demo.handover_point, 0.0, atol=1e-12)
        assert np.ptp(hand[times <= demo.hand_start], axis=0).max() < 1e-12
        noise = demo.demonstration.human_positions - hand
        assert 0.5 * CONFIG.tracker_noise < noise.std() < 1.5 * CONFIG.tracker_noise


def test_check_joints_rejects_a_branch_flip_and_a_jump():
    q = np.tile(np.array(CONFIG.home), (10, 1))
    flipped = q.copy()
    flipped[5:, 2] = -flipped[5:, 2]
    with pytest.raises(DemonstrationError, match="speed|elbow"):
        check_joints(ROBOT, flipped, CONFIG.period, "flip")
    slow_flip = q.copy()
    slow_flip[:, 4] = np.linspace(np.pi / 2, -np.pi / 2, 10)
    with pytest.raises(DemonstrationError, match="wrist"):
        check_joints(ROBOT, slow_flip, 1.0, "wrist")


@pytest.mark.parametrize("spec", HANDOVER_SPECS)
def test_specs_load_in_both_timings(spec, dataset):
    recorded, samples = load_pair(spec, "recorded"), load_pair(spec, "samples")
    family = spec.split(":")[1]
    expected = [d.demonstration.name for d in dataset if family in ("all", d.family)]
    assert [d.name for d in recorded] == [d.name for d in samples] == expected
    assert recorded[0].human_axes == ("x", "y", "z") and len(recorded[0].joint_names) == 6
    assert len({len(d) for d in samples}) == 1  # index-aligned
    for r, s in zip(recorded, samples, strict=True):
        np.testing.assert_allclose(s.robot_positions[[0, -1]], r.robot_positions[[0, -1]], atol=1e-12)


def test_unknown_family_and_timing():
    with pytest.raises(DemonstrationError, match="unknown handover family 'kitchen'.*chest, bin, shelf"):
        load_pair("handover:kitchen")
    with pytest.raises(DemonstrationError, match="unknown timing"):
        load_handover("chest", timing="wall")


def test_each_family_is_a_task_and_load_tasks_joins_them():
    from hdb_collab.datasets import load_tasks

    demos = load_tasks(["handover:chest", "handover:shelf"])
    assert {d.task for d in demos} == {"handover:chest", "handover:shelf"}
    assert [d.task for d in load_pair("handover:bin", "samples")] == ["handover:bin"] * 24
    with pytest.raises(DemonstrationError, match="do not share a database"):
        load_tasks(["handover:chest", "GShape:JShape"])
    assert {d.task for d in load_tasks(["GShape:JShape@coupled"])} == {"GShape:JShape@coupled"}
