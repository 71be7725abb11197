"""Nodes as real processes on one ROS domain, for the demo, the live benchmark and the node tests.

Every child gets the same environment (domain, localhost discovery, UDP transport, Fast DDS with
``config/fastdds_localhost.xml``: a restarted node is matched again within a second), writes its
output to ``<logs>/<name>.log``, and is stopped with SIGINT, then SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hdb_collab.core.stop_signals import held_signals

ROS_ENVIRONMENT = {
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
    "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
    "PYTHONUNBUFFERED": "1",
}


DISCOVERY_PROFILE = Path(__file__).parents[2] / "config" / "fastdds_localhost.xml"
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def discovery_profile() -> dict[str, str]:
    """The Fast DDS profile variable for this checkout's profile, unless the user set their own."""
    if PROFILE_VARIABLE in os.environ or not DISCOVERY_PROFILE.is_file():
        return {}
    return {PROFILE_VARIABLE: str(DISCOVERY_PROFILE)}


def use_discovery_profile() -> None:
    """Use the profile in this process too (before its first ROS context: Fast DDS reads it once)."""
    os.environ.update(discovery_profile())


class ProcessError(RuntimeError):
    """A child failed; the message ends with the tail of its log."""


@contextmanager
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other user of ``domain_coordinator`` on this machine holds meanwhile.

    ``domain_coordinator.domain_id`` catches an ``OSError`` raised in its body and retries; the
    body's errors are carried past it here instead.
    """
    from domain_coordinator import domain_id

    error: BaseException | None = None
    with domain_id() as domain:
        try:
            yield domain
        except BaseException as raised:  # noqa: BLE001 - re-raised below, unchanged
            error = raised
    if error is not None:
        raise error


def ros_environment(domain: int) -> dict[str, str]:
    """This process's environment on ROS domain ``domain``, discovery limited to this machine."""
    return {**os.environ, **ROS_ENVIRONMENT, **discovery_profile(), "ROS_DOMAIN_ID": str(domain)}


def node_command(module: str, *arguments: str) -> list[str]:
    """``python -m hdb_collab.nodes.<module> ...`` with this interpreter."""
    return [sys.executable, "-m", f"hdb_collab.nodes.{module}", *arguments]


class ProcessGroup:
    """Children started together and always stopped together (a context manager)."""

    def __init__(self, domain: int, logs: Path) -> None:
        self.environment = ros_environment(domain)
        self.logs = Path(logs)
        self.logs.mkdir(parents=True, exist_ok=True)
        self.children: dict[str, subprocess.Popen] = {}

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def log_path(self, name: str) -> Path:
        return self.logs / f"{name}.log"

    def log(self, name: str, lines: int = 30) -> str:
        path = self.log_path(name)
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:]) if path.exists() else ""

    def start(self, name: str, command: list[str], environment: dict[str, str] | None = None) -> subprocess.Popen:
        """Start a child; a stop signal meanwhile waits until it is among ``children``: raised inside
        ``Popen`` after the fork, it left a child nobody stopped."""
        if name in self.children and self.children[name].poll() is None:
            raise ProcessError(f"{name} is already running")
        with held_signals(), open(self.log_path(name), "w") as log:
            self.children[name] = subprocess.Popen(
                command,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env={**self.environment, **(environment or {})},
                start_new_session=True,
            )
        return self.children[name]

    def wait(self, name: str, timeout: float) -> int:
        """Wait for a child to exit; raises ``ProcessError`` if it fails or overruns."""
        child = self.children[name]
        try:
            code = child.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop(name)
            raise ProcessError(f"{name} did not finish within {timeout} s:\n{self.log(name)}") from None
        if code != 0:
            raise ProcessError(f"{name} exited with {code}:\n{self.log(name)}")
        return code

    def run(self, name: str, command: list[str], timeout: float) -> int:
        self.start(name, command)
        return self.wait(name, timeout)

    def wait_for_log(self, name: str, pattern: str, timeout: float = 60.0, count: int = 1) -> None:
        """Wait until a child's log has ``count`` lines matching ``pattern`` (an event, not a fixed delay)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if len(re.findall(pattern, self.log_path(name).read_text(errors="replace"))) >= count:
                return
            if not self.alive(name):
                break
            time.sleep(0.05)
        raise ProcessError(f"{name} logged no {pattern!r} (x{count}):\n{self.log(name)}")

    def alive(self, name: str) -> bool:
        return self.children[name].poll() is None

    def stop(self, name: str, timeout: float = 15.0) -> int | None:
        """SIGINT (a clean shutdown), then SIGTERM, then SIGKILL; returns the exit code."""
        child = self.children.get(name)
        if child is None:
            return None
        for sig, grace in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if child.poll() is not None:
                break
            try:
                child.send_signal(sig)
                child.wait(grace)
            except subprocess.TimeoutExpired:
                continue
            except ProcessLookupError:
                break
        return child.poll()

    def close(self) -> None:
        """Stop every child, the last started first; a stop signal meanwhile waits until all are:
        raised while one was being stopped, it left the rest running."""
        with held_signals():
            for name in reversed(list(self.children)):
                self.stop(name)
