"""The robot's joints as heard on ``joint_states``: the newest value of each joint, whoever sent it.

An arm's driver and a gripper's often publish on the same topic, each its own joints. Taking the
newest message as the robot's state lost the arm whenever the gripper spoke last: no start for a
trajectory, a model refused for joints the robot has. robot_state_publisher and MoveIt keep each
joint's newest value instead; so does this.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hdb_collab.live.conversions import ConversionError, joint_values


@dataclass(frozen=True)
class JointReading:
    """Wanted joints' newest values ``(J,)`` and when each was stamped and received (integer ns)."""

    positions: np.ndarray
    velocities: np.ndarray | None  # None unless every joint's newest message gave a finite velocity
    stamps_ns: np.ndarray
    received_ns: np.ndarray


class JointStates:
    """Each joint's newest position and velocity, from every ``sensor_msgs/JointState`` heard."""

    def __init__(self) -> None:
        # name -> (position, velocity or NaN when its message gave none, stamp, received)
        self._joints: dict[str, tuple[float, float, int, int]] = {}
        self._lock = threading.Lock()  # a node's executor updates, its worker thread reads
        self.newest_received_ns: int | None = None

    @property
    def names(self) -> list[str]:
        """Every joint heard so far, in the order first heard."""
        with self._lock:
            return list(self._joints)

    def update(
        self, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float], stamp: int, received: int
    ) -> None:
        """Take one message's joints; ``ConversionError`` (nothing taken) when it cannot be read.

        Velocities count only when the message has one per joint (the message's own rule); a
        non-finite one counts as none (drivers that do not measure velocity send NaN).
        """
        names = list(names)
        positions = joint_values(names, positions, names, "JointState.position")  # checks count and repeats
        given = len(velocities) == len(names)
        values = {
            name: (float(positions[k]), float(velocities[k]) if given else np.nan, stamp, received)
            for k, name in enumerate(names)
        }
        with self._lock:
            self._joints.update(values)
            self.newest_received_ns = received

    def reading(self, wanted: Sequence[str]) -> JointReading:
        """The ``wanted`` joints, in that order; ``ConversionError`` naming those never heard."""
        with self._lock:
            missing = [name for name in wanted if name not in self._joints]
            held = [self._joints[name] for name in wanted if not missing]
        if missing:
            raise ConversionError(f"joint(s) {missing} missing from joint_states (has {self.names})")
        values = np.array([(p, v) for p, v, _, _ in held], dtype=float).reshape(len(wanted), 2)
        times = np.array([(s, r) for _, _, s, r in held], dtype=np.int64).reshape(len(wanted), 2)  # ns: not floats
        velocities = values[:, 1]
        return JointReading(
            positions=values[:, 0],
            velocities=velocities if np.all(np.isfinite(velocities)) else None,
            stamps_ns=times[:, 0],
            received_ns=times[:, 1],
        )
