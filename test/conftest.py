"""Shared fixtures: small synthetic demonstrations that build in milliseconds, and node processes."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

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
