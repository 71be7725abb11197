"""A UR5-like arm: forward kinematics, geometric Jacobian and damped-least-squares IK tracking.

Standard Denavit-Hartenberg parameters of the UR5 (Universal Robots): ``T_i = Rz(q_i) Tz(d_i)
Tx(a_i) Rx(alpha_i)``. The base frame is placed in the world by ``base`` (a 4x4 transform), so the
data sets can put the robot across a table from the person. Everything is vectorised over leading
dimensions; no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)


def _readonly(values: object) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array


def yaw_transform(xyz: tuple[float, float, float], yaw: float) -> np.ndarray:
    """A 4x4 transform: rotation ``yaw`` about z, then translation ``xyz``."""
    c, s = np.cos(yaw), np.sin(yaw)
    transform = np.eye(4)
    transform[:2, :2] = [[c, -s], [s, c]]
    transform[:3, 3] = xyz
    return transform


@dataclass(frozen=True, eq=False)
class UR5:
    """Kinematics of a UR5 (standard DH, metres) placed at ``base`` in the world.

    ``lower`` and ``upper`` are the joint limits used by the data set: the UR5's +-2 pi on every
    joint except the elbow, kept within +-pi (beyond it the forearm hits the upper arm).
    """

    d: np.ndarray = field(default_factory=lambda: _readonly([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]))
    a: np.ndarray = field(default_factory=lambda: _readonly([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]))
    alpha: np.ndarray = field(default_factory=lambda: _readonly([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]))
    base: np.ndarray = field(default_factory=lambda: _readonly(np.eye(4)))
    lower: np.ndarray = field(default_factory=lambda: _readonly([-2 * np.pi, -2 * np.pi, -np.pi] + [-2 * np.pi] * 3))
    upper: np.ndarray = field(default_factory=lambda: _readonly([2 * np.pi, 2 * np.pi, np.pi] + [2 * np.pi] * 3))
    max_speed: float = np.pi  # rad/s, the UR5's joint speed limit

    def __post_init__(self) -> None:
        for name in ("d", "a", "alpha", "base", "lower", "upper"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))

    def frames(self, q: np.ndarray) -> np.ndarray:
        """World transforms ``(..., 7, 4, 4)`` of the base and of every link frame for joints ``q (..., 6)``."""
        q = np.asarray(q, dtype=float)
        ct, st = np.cos(q), np.sin(q)
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        links = np.zeros((*q.shape, 4, 4))
        links[..., 0, 0], links[..., 0, 1], links[..., 0, 2], links[..., 0, 3] = ct, -st * ca, st * sa, self.a * ct
        links[..., 1, 0], links[..., 1, 1], links[..., 1, 2], links[..., 1, 3] = st, ct * ca, -ct * sa, self.a * st
        links[..., 2, 1], links[..., 2, 2], links[..., 2, 3] = sa, ca, self.d
        links[..., 3, 3] = 1.0
        frames = [np.broadcast_to(self.base, (*q.shape[:-1], 4, 4))]
        for i in range(6):
            frames.append(frames[-1] @ links[..., i, :, :])
        return np.stack(frames, axis=-3)

    def tool(self, q: np.ndarray) -> np.ndarray:
        """The tool flange's world transform ``(..., 4, 4)``."""
        return self.frames(q)[..., -1, :, :]

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        """The tool flange's world position ``(..., 3)``: forward kinematics of joints ``(..., 6)``."""
        return self.tool(q)[..., :3, 3]

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geometric Jacobian ``(..., 6, 6)`` (linear rows, then angular) and the tool transform ``(..., 4, 4)``."""
        frames = self.frames(q)
        axes = frames[..., :-1, :3, 2]  # z of frame i-1 is joint i's axis
        origins = frames[..., :-1, :3, 3]
        tip = frames[..., -1:, :3, 3]
        linear = np.cross(axes, tip - origins)
        return np.concatenate([linear, axes], axis=-1).swapaxes(-1, -2), frames[..., -1, :, :]


def pose_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """6-D error ``(..., 6)``: position difference and the rotation vector taking ``current`` to ``target``.

    Beyond 90 degrees the axis comes from the symmetric part of the rotation, ``cos I + (1 - cos) a a^T``,
    its sign from the skew part: the skew part alone vanishes at 180 degrees, and read a half turn as
    no error at all.
    """
    rotation = target[..., :3, :3] @ np.swapaxes(current[..., :3, :3], -1, -2)
    cos = np.clip((np.trace(rotation, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    skew = np.stack(
        [
            rotation[..., 2, 1] - rotation[..., 1, 2],
            rotation[..., 0, 2] - rotation[..., 2, 0],
            rotation[..., 1, 0] - rotation[..., 0, 1],
        ],
        axis=-1,
    )
    sin = np.sin(angle)
    scale = np.where(sin > 1e-9, angle / (2 * np.where(sin > 1e-9, sin, 1.0)), 0.5)
    rotation_vector = scale[..., None] * skew
    wide = cos < 0
    if np.any(wide):
        outer = ((rotation + np.swapaxes(rotation, -1, -2)) / 2 - cos[..., None, None] * np.eye(3)) / np.where(
            wide, 1 - cos, 1.0
        )[..., None, None]
        diagonal = np.diagonal(outer, axis1=-2, axis2=-1)
        largest = np.argmax(diagonal, axis=-1)[..., None, None]
        column = np.take_along_axis(outer, largest, axis=-1)[..., 0]  # a * a_k
        axis = column / np.sqrt(np.maximum(np.take_along_axis(diagonal, largest[..., 0], axis=-1), 1e-300))
        axis *= np.where(np.sum(axis * skew, axis=-1) < 0, -1.0, 1.0)[..., None]
        rotation_vector = np.where(wide[..., None], angle[..., None] * axis, rotation_vector)
    return np.concatenate([target[..., :3, 3] - current[..., :3, 3], rotation_vector], axis=-1)


@dataclass(frozen=True)
class IKConfig:
    """Damped least squares: damping, iterations per path point and the tolerances that stop them."""

    damping: float = 1e-3  # lambda^2 of (J J^T + lambda^2 I)
    iterations: int = 50
    position_tolerance: float = 1e-7  # metres
    rotation_tolerance: float = 1e-6  # radians


class IKError(RuntimeError):
    """The tool path cannot be followed (a point not reached within the tolerance)."""


def track_path(robot: UR5, poses: np.ndarray, q_start: np.ndarray, config: IKConfig | None = None) -> np.ndarray:
    """Joints ``(B, T, 6)`` following tool poses ``(B, T, 4, 4)``, each point seeded from the previous solution.

    Damped least squares on the 6-D pose error, batched over the ``B`` paths. Seeding from the
    previous point keeps the solution on one IK branch along a smooth path; ``q_start (B, 6)``
    must reach ``poses[:, 0]``. Raises ``IKError`` when a point is not reached.
    """
    config = config or IKConfig()
    poses = np.asarray(poses, dtype=float)
    q = np.array(q_start, dtype=float)
    out = np.empty((*poses.shape[:2], 6))
    for t in range(poses.shape[1]):
        for _ in range(config.iterations):
            jacobian, tool = robot.jacobian(q)
            error = pose_error(poses[:, t], tool)
            done = (np.linalg.norm(error[:, :3], axis=1) < config.position_tolerance) & (
                np.linalg.norm(error[:, 3:], axis=1) < config.rotation_tolerance
            )
            if done.all():
                break
            gram = jacobian @ jacobian.swapaxes(-1, -2) + config.damping * np.eye(6)
            step = jacobian.swapaxes(-1, -2) @ np.linalg.solve(gram, error[..., None])
            q = q + np.where(done[:, None], 0.0, step[..., 0])
        else:
            worst = int(np.argmax(np.linalg.norm(error, axis=1)))
            raise IKError(
                f"path {worst}, point {t}: pose error {np.linalg.norm(error[worst]):.2e} after "
                f"{config.iterations} iterations (unreachable or singular)"
            )
        out[:, t] = q
    return out
