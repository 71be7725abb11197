import numpy as np
import pytest

from hdb_collab.core import Demonstration, DemonstrationError, state_vectors
from hdb_collab.core.demonstrations import check_consistent


def make(name="d", human=None, robot=None, period=0.1, axes=("x", "y"), joints=("a",)):
    human = np.zeros((5, 2 * len(axes))) if human is None else human
    robot = np.zeros((5, 2 * len(joints))) if robot is None else robot
    return Demonstration(name, human, robot, period, axes, joints)


def test_state_vectors_interleave_positions_and_central_velocities():
    p = np.stack([np.arange(5.0) ** 2, np.arange(5.0)], axis=1)
    s = state_vectors(p, 0.5)
    assert s.shape == (5, 4)
    np.testing.assert_array_equal(s[:, 0::2], p)
    np.testing.assert_allclose(s[2, 1], (9.0 - 1.0) / (2 * 0.5))
    np.testing.assert_allclose(s[:, 3], 2.0)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"human": np.full((5, 4), np.nan)}, "human states has 20 non-finite"),
        ({"robot": np.array([[0.0, np.inf]] * 5)}, "robot states has 5 non-finite"),
        ({"human": np.zeros((6, 4))}, "human states have 6 samples but robot states 5"),
        ({"human": np.zeros((1, 4)), "robot": np.zeros((1, 2))}, "1 sample(s), needs at least 2"),
        ({"human": np.zeros((5, 3))}, "human states has 3 columns, expected 4"),
        ({"robot": np.zeros(5)}, "robot states must be 2-D"),
        ({"period": -1.0}, "period must be positive"),
        ({"axes": ("x", "x")}, "human_axes names 'x' more than once"),
        ({"joints": ("elbow", "elbow")}, "joint_names names 'elbow' more than once"),
    ],
)
def test_bad_demonstrations_name_the_demo_and_field(kwargs, fragment):
    with pytest.raises(DemonstrationError) as error:
        make(name="left_arm_07", **kwargs)
    assert "left_arm_07" in str(error.value)
    assert fragment in str(error.value)


def test_inconsistent_sets_are_refused_naming_the_demo():
    a = make("a")
    with pytest.raises(DemonstrationError, match="'b'.*joint names"):
        check_consistent([a, make("b", joints=("z",))])
    with pytest.raises(DemonstrationError, match="'c'.*period"):
        check_consistent([a, make("c", period=0.2)])
    with pytest.raises(DemonstrationError, match="'d'.*human axes"):
        check_consistent([a, make("d", axes=("x", "z"))])


def test_demonstration_arrays_are_read_only():
    demo = make()
    with pytest.raises(ValueError, match="read-only"):
        demo.human[0, 0] = 1.0


def test_a_nan_position_is_named_where_the_user_put_it_not_in_the_velocities_it_spreads_to():
    human = np.zeros((6, 2))
    human[1, 0] = np.nan  # the differences spread it to the velocities of samples 0 and 2
    with pytest.raises(DemonstrationError, match="human positions has 1 non-finite value.*first at sample 1, column 0"):
        Demonstration.from_positions("d", human, np.zeros((6, 1)), 0.1, ("x", "y"), ("a",))


@pytest.mark.filterwarnings("error")
def test_from_positions_refuses_a_zero_period_before_dividing_by_it():
    """Before: numpy's 'invalid value encountered in divide' from the central differences came first."""
    with pytest.raises(DemonstrationError, match="'d': period must be positive and finite, got 0.0"):
        Demonstration.from_positions("d", np.zeros((5, 2)), np.zeros((5, 1)), 0.0, ("x", "y"), ("a",))
