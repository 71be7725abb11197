"""A node in the orchestrating process (demo, benchmark, tests) that watches the graph.

It waits for discovery (subscribers and publishers on a topic) instead of sleeping, on its own
context and domain. Graph queries read the middleware's discovery cache: no spinning is needed.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import rclpy
from rclpy.node import Node


class DiscoveryTimeout(RuntimeError):
    """The graph did not reach the expected state in time."""


class GraphProbe:
    """``with GraphProbe(domain) as probe: probe.wait_for_subscribers("/topic", 2)``."""

    def __init__(self, domain: int, name: str = "hdb_probe") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)

    def __enter__(self) -> GraphProbe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def _wait(self, what: str, count: Callable[[], int], expected: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while (found := count()) < expected:
            if time.monotonic() > deadline:
                raise DiscoveryTimeout(f"{what}: {found} of {expected} after {timeout} s")
            time.sleep(0.02)

    def wait_for_subscribers(self, topic: str, expected: int, timeout: float = 30.0) -> None:
        self._wait(f"subscribers of {topic}", lambda: self.node.count_subscribers(topic), expected, timeout)

    def wait_for_publishers(self, topic: str, expected: int, timeout: float = 30.0) -> None:
        self._wait(f"publishers of {topic}", lambda: self.node.count_publishers(topic), expected, timeout)
