"""Each joint's newest value, from every publisher on joint_states (an arm and a gripper apart)."""

import numpy as np
import pytest

from hdb_collab.live.conversions import ConversionError
from hdb_collab.live.joint_states import JointStates

STAMP = 1_800_000_000_123_456_789  # beyond float64's integers: stamps must stay integers


def test_an_arm_and_a_gripper_publishing_apart_make_one_robot():
    joints = JointStates()
    joints.update(["shoulder", "elbow"], [0.5, -1.0], [0.1, 0.2], STAMP, STAMP + 7)
    joints.update(["gripper"], [0.02], [], STAMP + 1000, STAMP + 1010)  # spoke last, no velocity
    arm = joints.reading(["elbow", "shoulder"])
    np.testing.assert_array_equal(arm.positions, [-1.0, 0.5])
    np.testing.assert_array_equal(arm.velocities, [0.2, 0.1])
    assert arm.stamps_ns.tolist() == [STAMP, STAMP] and arm.received_ns.tolist() == [STAMP + 7] * 2
    whole = joints.reading(["shoulder", "gripper"])
    assert whole.velocities is None  # the gripper gave none
    assert whole.stamps_ns.tolist() == [STAMP, STAMP + 1000]
    assert joints.names == ["shoulder", "elbow", "gripper"] and joints.newest_received_ns == STAMP + 1010


def test_a_joint_takes_its_newest_value_and_a_nan_velocity_counts_as_none():
    joints = JointStates()
    joints.update(["a", "b"], [0.0, 0.0], [1.0, 1.0], 1, 2)
    joints.update(["b"], [3.0], [np.nan], 5, 6)
    reading = joints.reading(["a", "b"])
    np.testing.assert_array_equal(reading.positions, [0.0, 3.0])
    assert reading.velocities is None and reading.stamps_ns.tolist() == [1, 5]
    np.testing.assert_array_equal(joints.reading(["a"]).velocities, [1.0])


@pytest.mark.parametrize(
    ("names", "positions", "reason"),
    [
        (["a", "a", "b"], [0.0, 2.0, 0.0], "names joint 'a' more than once"),
        (["a", "b"], [0.0], "JointState.position has 1 values for 2 joint names"),
    ],
)
def test_a_message_that_cannot_be_read_is_refused_whole(names, positions, reason):
    joints = JointStates()
    joints.update(["a", "b"], [1.0, 1.0], [], 1, 1)
    with pytest.raises(ConversionError, match=reason):
        joints.update(names, positions, [], 2, 2)
    np.testing.assert_array_equal(joints.reading(["a", "b"]).positions, [1.0, 1.0])
    assert joints.newest_received_ns == 1


def test_a_joint_never_heard_is_named():
    joints = JointStates()
    joints.update(["a"], [1.0], [], 1, 1)
    with pytest.raises(ConversionError, match=r"joint\(s\) \['b'\] missing from joint_states \(has \['a'\]\)"):
        joints.reading(["a", "b"])
