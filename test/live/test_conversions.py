from types import SimpleNamespace as NS

import numpy as np
import pytest

from hdb_collab.live.conversions import (
    ConversionError,
    check_axes,
    joint_trajectory_arrays,
    path_points,
    pose_position,
    split_ns,
    stamp_ns,
)


def stamp(sec=0, nanosec=0):
    return NS(sec=sec, nanosec=nanosec)


def test_stamps_round_trip_through_integer_nanoseconds():
    assert stamp_ns(stamp(3, 5)) == 3_000_000_005
    assert split_ns(3_000_000_005) == (3, 5)
    assert split_ns(999_999_999) == (0, 999_999_999)


def test_pose_positions_are_read_along_the_axes():
    pose = NS(pose=NS(position=NS(x=1.0, y=2.0, z=3.0)))
    np.testing.assert_array_equal(pose_position(pose, ("y", "x")), [2.0, 1.0])
    with pytest.raises(ConversionError, match="distinct names"):
        check_axes(["x", "w"])
    with pytest.raises(ConversionError, match="'x' twice"):
        check_axes(["x", "x"])


def test_joint_trajectories_read_back_from_the_encoding():
    from hdb_collab.bags import typestore
    from hdb_collab.live.conversions import encode_joint_trajectory

    times = np.array([0.0, 0.02, 1.5])
    positions = np.array([[0.0, 1.0], [0.1, 1.1], [0.2, 1.2]])
    data = encode_joint_trajectory(0, "", ["j1", "j2"], times, positions)
    message = typestore().deserialize_cdr(data, "trajectory_msgs/msg/JointTrajectory")
    assert message.points[2].time_from_start.sec == 1 and message.points[2].time_from_start.nanosec == 500_000_000
    names, t, p, v = joint_trajectory_arrays(message)
    assert names == ["j1", "j2"] and v is None
    np.testing.assert_allclose(t, times)
    np.testing.assert_array_equal(p, positions)
    with pytest.raises(ConversionError, match="no points"):
        joint_trajectory_arrays(NS(joint_names=["j1"], points=[]))


def test_a_path_hold_becomes_a_repeated_last_point():
    times, points = path_points(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), duration=1.5)
    np.testing.assert_array_equal(times, [0.0, 1.0, 1.5])
    np.testing.assert_array_equal(points, [[0.0], [1.0], [1.0]])
    times, _ = path_points(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), duration=1.0)
    assert times.tolist() == [0.0, 1.0]


@pytest.mark.parametrize("frame", ["", "world", "map1"])
def test_paths_encode_one_pose_per_row_with_the_header(frame):
    from hdb_collab.bags import typestore
    from hdb_collab.live.conversions import encode_path

    data = encode_path(5_000_000_007, frame, ("x", "z"), np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]))
    message = typestore().deserialize_cdr(data, "nav_msgs/msg/Path")
    assert message.header.frame_id == frame and stamp_ns(message.header.stamp) == 5_000_000_007
    assert [stamp_ns(p.header.stamp) for p in message.poses] == [5_000_000_007] * 3
    assert [p.header.frame_id for p in message.poses] == [frame] * 3
    assert (message.poses[1].pose.position.x, message.poses[1].pose.position.y) == (3.0, 0.0)
    assert message.poses[1].pose.position.z == 4.0 and message.poses[0].pose.orientation.w == 1.0


@pytest.mark.parametrize("joints", [["j"], ["joint_1", "joint_2"], ["a", "bb", "ccc"]])
@pytest.mark.parametrize("with_velocities", [True, False])
def test_encoded_trajectories_decode_as_jazzy_messages(joints, with_velocities):
    from hdb_collab.bags import typestore
    from hdb_collab.live.conversions import encode_joint_trajectory

    rng = np.random.default_rng(len(joints))
    times = np.arange(7) * 0.05
    positions = rng.normal(size=(7, len(joints)))
    velocities = rng.normal(size=(7, len(joints))) if with_velocities else None
    data = encode_joint_trajectory(1_700_000_000_123_456_789, "world", joints, times, positions, velocities)
    message = typestore().deserialize_cdr(data, "trajectory_msgs/msg/JointTrajectory")
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert message.header.frame_id == "world" and list(message.joint_names) == joints
    names, t, p, v = joint_trajectory_arrays(message)
    np.testing.assert_allclose(t, times)
    np.testing.assert_array_equal(p, positions)
    if with_velocities:
        np.testing.assert_array_equal(v, velocities)
    else:
        assert all(len(point.velocities) == 0 for point in message.points)


def irregular_trajectory(rng: np.random.Generator, points: int, joints: int) -> bytes:
    """A JointTrajectory as another publisher might send it: points with and without velocities,
    accelerations and efforts of any length (serialised by rosbags, not by our encoder)."""
    from hdb_collab.bags import typestore

    store = typestore()
    types = {name.rsplit("/", 1)[1]: cls for name, cls in store.types.items()}
    point = types["JointTrajectoryPoint"]
    duration, time, header = types["Duration"], types["Time"], types["Header"]

    def values(count):
        return rng.normal(size=count)

    msg = types["JointTrajectory"](
        header=header(stamp=time(sec=int(rng.integers(0, 2**31)), nanosec=int(rng.integers(0, 10**9))), frame_id="w"),
        joint_names=[f"j{'x' * int(rng.integers(0, 5))}{i}" for i in range(joints)],
        points=[
            point(
                positions=values(joints),
                velocities=values(joints if rng.random() < 0.8 else 0),
                accelerations=values(int(rng.integers(0, 3)) if rng.random() < 0.3 else 0),
                effort=values(int(rng.integers(0, 3)) if rng.random() < 0.3 else 0),
                time_from_start=duration(sec=int(rng.integers(-2, 50)), nanosec=int(rng.integers(0, 10**9))),
            )
            for _ in range(points)
        ],
    )
    return bytes(store.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory"))


def assert_decodes_as_the_message(data: bytes) -> None:
    from hdb_collab.bags import typestore
    from hdb_collab.live.conversions import decode_joint_trajectory

    message = typestore().deserialize_cdr(data, "trajectory_msgs/msg/JointTrajectory")
    names, times, positions, velocities = joint_trajectory_arrays(message)
    decoded = decode_joint_trajectory(data)
    assert decoded.stamp_ns == stamp_ns(message.header.stamp) and decoded.frame_id == message.header.frame_id
    assert decoded.joint_names == names
    np.testing.assert_array_equal(decoded.times, times)
    np.testing.assert_array_equal(decoded.positions, positions)
    if velocities is None:
        assert decoded.velocities is None
    else:
        np.testing.assert_array_equal(decoded.velocities, velocities)
    fields = ("positions", "velocities", "accelerations", "effort")
    counted = [[len(getattr(point, field)) for field in fields] for point in message.points]
    np.testing.assert_array_equal(decoded.field_lengths, counted)


@pytest.mark.parametrize("seed", range(40))
def test_raw_trajectories_decode_to_what_the_message_holds(seed):
    from hdb_collab.live.conversions import encode_joint_trajectory

    rng = np.random.default_rng(seed)
    points, joints = int(rng.integers(1, 60)), int(rng.integers(1, 8))
    names = [f"joint_{'n' * int(rng.integers(0, 6))}{i}" for i in range(joints)]
    times = np.cumsum(rng.uniform(0.0, 0.1, points))
    velocities = rng.normal(size=(points, joints)) if seed % 2 else None
    assert_decodes_as_the_message(
        encode_joint_trajectory(
            int(rng.integers(0, 2**60)), "f" * (seed % 5), names, times, rng.normal(size=(points, joints)), velocities
        )
    )
    assert_decodes_as_the_message(irregular_trajectory(rng, points, joints))


def test_a_damaged_raw_trajectory_is_a_conversion_error_never_a_crash():
    from hdb_collab.live.conversions import decode_joint_trajectory, encode_joint_trajectory

    rng = np.random.default_rng(3)
    data = encode_joint_trajectory(5, "world", ["a", "b"], np.arange(50) * 0.01, rng.normal(size=(50, 2)))
    for cut in range(len(data)):
        with pytest.raises(ConversionError):
            decode_joint_trajectory(data[:cut])
    for _ in range(500):  # flipped bytes: read as some trajectory, or refused
        damaged = bytearray(data)
        damaged[int(rng.integers(4, len(data)))] ^= int(rng.integers(1, 256))
        try:
            decode_joint_trajectory(bytes(damaged))
        except ConversionError:
            pass
    with pytest.raises(ConversionError, match="no points"):
        decode_joint_trajectory(encode_joint_trajectory(5, "", ["a"], np.zeros(0), np.zeros((0, 1))))


def trajectory_with_positions(counts: list[int], joints: int) -> bytes:
    """CDR bytes (serialised by rosbags) of a JointTrajectory of ``joints`` names whose k-th point has
    ``counts[k]`` positions and as many velocities."""
    from hdb_collab.bags import typestore

    store = typestore()
    types = {name.rsplit("/", 1)[1]: cls for name, cls in store.types.items()}
    point, duration = types["JointTrajectoryPoint"], types["Duration"]
    msg = types["JointTrajectory"](
        header=types["Header"](stamp=types["Time"](sec=1, nanosec=2), frame_id="world"),
        joint_names=[f"j{i}" for i in range(joints)],
        points=[
            point(
                positions=np.arange(n, dtype=float) + k,
                velocities=np.ones(n),
                accelerations=np.zeros(0),
                effort=np.zeros(0),
                time_from_start=duration(sec=0, nanosec=10_000_000 * k),
            )
            for k, n in enumerate(counts)
        ],
    )
    return bytes(store.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory"))


@pytest.mark.parametrize(
    "counts",
    [
        [3, 3],  # every point one too many
        [1, 1, 1, 1, 1, 1, 1, 1],  # every point one too few (past the 4 read one by one)
        [2, 1, 2],  # one point short, among few
        [1] + [2] * 9,  # the first point short: the layout read from it is wrong for the rest
        [2] * 6 + [3] + [2] * 5,  # one point long, where the others' layout is laid without reading
        [2] * 11 + [0],  # the last point without positions
    ],
)
def test_a_raw_trajectory_whose_points_do_not_all_have_one_position_per_joint_is_refused(counts):
    """Read where the names' count says, a short point's positions would be taken from the bytes after it."""
    from hdb_collab.live.conversions import decode_joint_trajectory

    data = trajectory_with_positions(counts, joints=2)
    with pytest.raises(ConversionError, match="trajectory points do not all have 2 positions"):
        decode_joint_trajectory(data)


@pytest.mark.parametrize("counts", [[1] * 5, [3] * 5, [2, 2, 1, 2, 2]], ids=["short", "long", "uneven"])
def test_a_trajectory_message_whose_points_have_another_number_of_positions_than_joints_is_refused(counts):
    """Uneven points failed inside numpy ("inhomogeneous shape"), a ValueError but no ConversionError."""
    from hdb_collab.bags import typestore

    data = trajectory_with_positions(counts, joints=2)
    message = typestore().deserialize_cdr(data, "trajectory_msgs/msg/JointTrajectory")
    with pytest.raises(ConversionError, match="trajectory points do not all have 2 positions"):
        joint_trajectory_arrays(message)
