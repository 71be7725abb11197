"""Shared fixtures: small synthetic demonstrations that build in milliseconds, and node processes."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import csr_array

from hdb_collab.core import DatabaseConfig, Demonstration, HierarchicalDatabase
from hdb_collab.live.processes import ProcessGroup, ros_domain, use_discovery_profile


def synthetic_demos(n_demos: int = 5, seed: int = 0, period: float = 0.01) -> list[Demonstration]:
    """Curved 2-D reaches of different durations and end points; the robot mirrors them in joints."""
    rng = np.random.default_rng(seed)
    demos = []
    for i in range(n_demos):
        n = int(rng.integers(120, 180))
        s = np.linspace(0.0, 1.0, n)
        smooth = 10 * s**3 - 15 * s**4 + 6 * s**5
        end = np.array([10.0, 5.0]) + rng.normal(scale=0.8, size=2)
        bend = rng.normal(scale=0.5) + 2.0
        human = np.stack([end[0] * smooth, end[1] * smooth + bend * np.sin(np.pi * smooth)], axis=1)
        robot = np.stack([0.5 * np.cos(2.0 * smooth) + 0.1 * i, -1.2 * smooth**2], axis=1)
        demos.append(Demonstration.from_positions(f"demo{i}", human, robot, period, ("x", "y"), ("j1", "j2")))
    return demos


def write_damaged_crc_bag(bag: Path, damaged: bool = True) -> Path:
    """A bag folder ``bag`` of one ``data.mcap`` that stores chunk CRCs, as ros2 bag writes them (rosbags'
    writer stores none), with one bit of its one message flipped if ``damaged``."""
    from mcap.writer import CompressionType, Writer

    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  relative_file_paths: [data.mcap]\n")
    payload = bytes(range(64))
    with open(bag / "data.mcap", "wb") as handle:
        writer = Writer(handle, compression=CompressionType.NONE)
        writer.start()
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channel = writer.register_channel("/chatter", "cdr", schema)
        writer.add_message(channel, log_time=0, publish_time=0, data=b"\x00\x01\x00\x00" + payload)
        writer.finish()
    if damaged:
        data = bytearray((bag / "data.mcap").read_bytes())
        data[data.index(payload) + 10] ^= 0x01  # inside the message, in a chunk
        (bag / "data.mcap").write_bytes(bytes(data))
    return bag


def assert_same_levels(a: HierarchicalDatabase, b: HierarchicalDatabase) -> None:
    """Every level of ``a`` equals ``b``'s, field for field: the arrays and the sparse transition graphs."""
    assert a.depth == b.depth
    for la, lb in zip(a.levels, b.levels, strict=True):
        for field, value in vars(la).items():
            other = getattr(lb, field)
            if isinstance(value, csr_array):
                for part in ("data", "indices", "indptr"):
                    np.testing.assert_array_equal(getattr(value, part), getattr(other, part), f"{field}.{part}")
            else:
                np.testing.assert_array_equal(value, other, err_msg=field)


@pytest.fixture(scope="session")
def demos() -> list[Demonstration]:
    return synthetic_demos()


@pytest.fixture(scope="session")
def database(demos) -> HierarchicalDatabase:
    return HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=6)).fit(demos)


@pytest.fixture
def domain():
    """A ROS domain of this test's own (nodes of other tests do not hear it)."""
    with ros_domain() as reserved:
        yield reserved


@contextmanager
def ros_context() -> Iterator[object]:
    """An rclpy context for nodes made in this process, on a ROS domain of its own with discovery on
    this machine: what they publish (a recogniser's real path publisher) reaches no other test's nodes,
    as on domain 0, anyone's, it could. rclpy is imported here: the core's tests run without it."""
    import rclpy

    use_discovery_profile()
    with ros_domain() as reserved:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=reserved)
        try:
            yield context
        finally:
            rclpy.try_shutdown(context=context)


@pytest.fixture
def group(domain, tmp_path):
    """Child processes (nodes) on the test's domain, stopped at its end, logs in ``tmp_path/logs``."""
    with ProcessGroup(domain, tmp_path / "logs") as processes:
        yield processes
