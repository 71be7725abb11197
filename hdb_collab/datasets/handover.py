"""A seeded 3-D handover data set: the person's wrist reaches out, a UR5-like arm meets the hand there.

The scene (world frame, metres; z up, origin on the table top under the robot's base): the robot
stands on the table at the origin facing the person (its base yawed by pi, so its arm reaches
towards +x); the person stands across the table, their right hand resting on the table edge near
``rest``. A demonstration:

1. the hand rests for a random ``pre_rest``, then makes a minimum-jerk reach of duration
   ``(duration_base + duration_per_metre * distance) * exp(N(0, duration_spread))`` to a handover
   point drawn uniformly in its family's box, with an asymmetric speed profile (the time warp
   ``v + a v (1 - v)``, peak speed before mid-movement), curved by a bump ``4 s (1 - s) b``
   (``s`` the minimum-jerk progress; ``b`` lifts by ``lift`` and swerves sideways by ``N(0,
   lateral)``), then holds still; the tracker adds white noise ``tracker_noise`` per axis;
2. the robot leaves its home joints ``reaction`` seconds after the hand starts and brings its tool
   (flange) along a minimum-jerk straight line, its approach axis turning to the family's
   ``tool_pitch``, to the handover point, arriving ``meet_delay`` seconds after the hand; it holds
   for ``hold`` seconds, where the demonstration ends;
3. the joints come from damped-least-squares IK tracking the tool path, each point seeded from the
   previous one (``ur5.track_path``), and are checked: within the joint limits, below the UR5's
   joint speed, on one IK branch (no elbow or wrist flip) and the tool on the handover point.

The person's movement decides the robot's answer: where the hand goes, the tool must go.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np

from hdb_collab.core.demonstrations import Demonstration, DemonstrationError
from hdb_collab.core.trajectory import at_phase
from hdb_collab.datasets.series import min_jerk
from hdb_collab.datasets.ur5 import JOINT_NAMES, UR5, IKConfig, track_path, yaw_transform

HUMAN_AXES: tuple[str, ...] = ("x", "y", "z")
DEFAULT_SEED = 9
PREFIX = "handover:"
ALL = "all"


@dataclass(frozen=True)
class Family:
    """A handover task: the box the handover points are drawn in and the tool's approach pitch."""

    name: str
    low: tuple[float, float, float]
    high: tuple[float, float, float]
    tool_pitch: float  # radians the tool axis points below the horizontal (+x, towards the person)


FAMILIES: tuple[Family, ...] = (
    Family("chest", low=(0.50, -0.20, 0.38), high=(0.65, 0.25, 0.52), tool_pitch=0.0),
    Family("bin", low=(0.48, 0.12, 0.08), high=(0.62, 0.34, 0.18), tool_pitch=np.pi / 4),
    Family("shelf", low=(0.42, -0.30, 0.56), high=(0.52, -0.05, 0.66), tool_pitch=-np.pi / 9),
)


@dataclass(frozen=True)
class HandoverConfig:
    """Every parameter of the generator (times in seconds, lengths in metres, angles in radians)."""

    demos_per_family: int = 24
    period: float = 0.01  # a 100 Hz wrist tracker
    rest: tuple[float, float, float] = (0.88, 0.18, 0.02)
    rest_spread: float = 0.02  # std per axis of where the hand rests
    pre_rest: tuple[float, float] = (0.15, 0.35)
    duration_base: float = 0.45
    duration_per_metre: float = 0.9
    duration_spread: float = 0.12
    asymmetry: tuple[float, float] = (0.0, 0.3)
    lift: tuple[float, float] = (0.03, 0.10)
    lateral: float = 0.03
    tracker_noise: float = 0.002
    reaction: tuple[float, float] = (0.10, 0.25)
    meet_delay: tuple[float, float] = (0.20, 0.45)
    hold: float = 0.2
    joint_speed_cap: float = 2.0  # rad/s: a slower, collaborative speed than the UR5's pi
    base_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_yaw: float = np.pi
    home: tuple[float, ...] = (0.0, -2.0, 1.9, 0.1, np.pi / 2, 0.0)  # joints: tool at (0.30, 0.11, 0.42), to +x
    families: tuple[Family, ...] = FAMILIES
    ik: IKConfig = field(default_factory=IKConfig)

    def __post_init__(self) -> None:
        if self.demos_per_family < 1 or not self.period > 0 or len(self.home) != 6:
            raise ValueError(f"invalid handover configuration {self}")

    def robot(self) -> UR5:
        return UR5(base=yaw_transform(self.base_xyz, self.base_yaw))

    def family(self, name: str) -> Family:
        for family in self.families:
            if family.name == name:
                return family
        raise DemonstrationError(
            f"unknown handover family {name!r}; families: {', '.join(f.name for f in self.families)}"
        )


@dataclass(frozen=True, eq=False)
class HandoverDemo:
    """One generated demonstration and what it was made from."""

    demonstration: Demonstration
    family: str
    handover_point: np.ndarray  # (3,) where the hand stops and the tool meets it
    hand_start: float  # seconds from the first sample: the hand starts moving
    hand_arrival: float  # the hand reaches the handover point
    robot_arrival: float  # the tool reaches it
    hand: np.ndarray  # (T, 3) wrist positions before tracker noise
    tool: np.ndarray  # (T, 3) commanded tool positions


def _pitch(angle: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` about the world y axis tipping +x down by ``angle``."""
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.zeros((*np.shape(angle), 3, 3))
    rotation[..., 0, 0], rotation[..., 0, 2], rotation[..., 1, 1] = c, s, 1.0
    rotation[..., 2, 0], rotation[..., 2, 2] = -s, c
    return rotation


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(*bounds))


def draw_reach(config: HandoverConfig, family: Family, rng: np.random.Generator) -> dict:
    """The random parameters of one demonstration (the reach, its timing and the robot's delays)."""
    rest = np.asarray(config.rest) + rng.normal(scale=config.rest_spread, size=3)
    point = rng.uniform(family.low, family.high)
    distance = float(np.linalg.norm(point - rest))
    duration = (config.duration_base + config.duration_per_metre * distance) * np.exp(
        rng.normal(scale=config.duration_spread)
    )
    return {
        "rest": rest,
        "point": point,
        "pre_rest": _uniform(rng, config.pre_rest),
        "duration": float(duration),
        "asymmetry": _uniform(rng, config.asymmetry),
        "lift": _uniform(rng, config.lift),
        "swerve": float(rng.normal(scale=config.lateral)),
        "reaction": _uniform(rng, config.reaction),
        "meet_delay": _uniform(rng, config.meet_delay),
    }


def hand_positions(p: dict, times: np.ndarray) -> np.ndarray:
    """Noise-free wrist positions ``(T, 3)``: rest, curved minimum-jerk reach, hold."""
    v = np.clip((times - p["pre_rest"]) / p["duration"], 0.0, 1.0)
    s = min_jerk(v + p["asymmetry"] * v * (1.0 - v))
    line = p["point"] - p["rest"]
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(line, up)
    side /= np.linalg.norm(side)
    bump = p["lift"] * up + p["swerve"] * side
    return p["rest"] + s[:, None] * line + (4.0 * s * (1.0 - s))[:, None] * bump


def _tool_poses(home_pose: np.ndarray, drawn: list, start: np.ndarray, arrival: np.ndarray, times: np.ndarray):
    """Tool poses ``(B, T, 4, 4)``: minimum-jerk from home to each handover point, the approach pitching on the way."""
    s = min_jerk((times[None, :] - start[:, None]) / (arrival - start)[:, None])
    points = np.array([p["point"] for _, p in drawn])
    pitch = np.array([family.tool_pitch for family, _ in drawn])
    poses = np.broadcast_to(home_pose, (*s.shape, 4, 4)).copy()
    poses[..., :3, 3] = home_pose[:3, 3] + s[..., None] * (points - home_pose[:3, 3])[:, None, :]
    poses[..., :3, :3] = _pitch(s * pitch[:, None]) @ home_pose[:3, :3]
    return poses


def generate(config: HandoverConfig | None = None, seed: int = DEFAULT_SEED) -> list[HandoverDemo]:
    """``demos_per_family`` demonstrations of every family, in family order; the same for the same seed.

    A robot movement whose joints would exceed ``joint_speed_cap`` is slowed down (it arrives later):
    the joint path's shape does not depend on its timing, so its peak speed scales with 1 / duration.
    """
    config = config or HandoverConfig()
    robot = config.robot()
    home = np.asarray(config.home, dtype=float)
    home_pose = robot.tool(home)
    rng = np.random.default_rng(seed)
    drawn = [
        (family, draw_reach(config, family, rng)) for family in config.families for _ in range(config.demos_per_family)
    ]
    hand_arrival = np.array([p["pre_rest"] + p["duration"] for _, p in drawn])
    start = np.array([p["pre_rest"] + p["reaction"] for _, p in drawn])
    arrival = hand_arrival + np.array([p["meet_delay"] for _, p in drawn])
    for _ in range(3):
        times = np.arange(int(np.ceil((arrival.max() + config.hold) / config.period)) + 1) * config.period
        poses = _tool_poses(home_pose, drawn, start, arrival, times)
        joints = track_path(robot, poses, np.broadcast_to(home, (len(drawn), 6)), config.ik)
        peak = np.abs(np.diff(joints, axis=1)).max(axis=(1, 2)) / config.period
        if np.all(peak <= config.joint_speed_cap):
            break
        arrival = np.where(
            peak > config.joint_speed_cap, start + (arrival - start) * peak / config.joint_speed_cap * 1.01, arrival
        )

    demos = []
    counters: dict[str, int] = {}
    for b, (family, p) in enumerate(drawn):
        index = counters.get(family.name, 0)
        counters[family.name] = index + 1
        name = f"{PREFIX}{family.name}#{index}"
        length = int(np.ceil((arrival[b] + config.hold) / config.period)) + 1
        q = joints[b, :length]
        check_joints(robot, q, config.period, name)
        hand = hand_positions(p, times[:length])
        noisy = hand + rng.normal(scale=config.tracker_noise, size=hand.shape)
        demos.append(
            HandoverDemo(
                demonstration=Demonstration.from_positions(
                    name, noisy, q, config.period, HUMAN_AXES, JOINT_NAMES, task=f"{PREFIX}{family.name}"
                ),
                family=family.name,
                handover_point=p["point"],
                hand_start=p["pre_rest"],
                hand_arrival=float(hand_arrival[b]),
                robot_arrival=float(arrival[b]),
                hand=hand,
                tool=poses[b, :length, :3, 3],
            )
        )
    return demos


def check_joints(robot: UR5, q: np.ndarray, period: float, name: str) -> None:
    """Raise ``DemonstrationError`` unless joints ``(T, 6)`` stay in limits, below max speed and on one IK branch.

    The branch of the UR5's analytic IK is fixed by the shoulder side (the wrist centre's distance
    from the base axis beyond ``d4``), the sign of the elbow angle and of ``sin(wrist_2)``; a
    continuous path changes one only through a singularity, so each must keep its sign, with a margin.
    """
    if np.any(q < robot.lower) or np.any(q > robot.upper):
        raise DemonstrationError(f"{name}: joints leave the limits")
    speed = np.abs(np.diff(q, axis=0)).max() / period
    if speed > robot.max_speed:
        raise DemonstrationError(f"{name}: joint speed {speed:.2f} rad/s over {robot.max_speed:.2f}")
    wrist_centre = np.linalg.solve(robot.base, robot.frames(q)[:, 5, :, 3].T).T  # base frame
    shoulder = np.hypot(wrist_centre[:, 0], wrist_centre[:, 1]) - robot.d[3]
    for label, indicator in (("shoulder", shoulder), ("elbow", q[:, 2]), ("wrist", np.sin(q[:, 4]))):
        if np.any(np.sign(indicator) != np.sign(indicator[0])) or np.abs(indicator).min() < 0.05:
            raise DemonstrationError(f"{name}: the {label} passes a singularity (IK branch change)")


SPECS: tuple[str, ...] = tuple(f"{PREFIX}{name}" for name in (*(f.name for f in FAMILIES), ALL))


@cache
def generated(seed: int = DEFAULT_SEED) -> tuple[HandoverDemo, ...]:
    """The data set of the default configuration for ``seed`` (cached: a runner loads it once per fold)."""
    return tuple(generate(HandoverConfig(), seed))


def load_handover(family: str | None = None, seed: int = DEFAULT_SEED, timing: str = "recorded") -> list[Demonstration]:
    """The demonstrations of one family (``None``: all, in family order), as the LASA pairs' timings give them.

    ``recorded`` keeps every demonstration's duration at the tracker's period; ``samples`` reads
    each at as many index-aligned samples as the mean length (index = phase, as LASA's 1000).
    """
    if family is not None:
        HandoverConfig().family(family)  # raises, naming the families
    demos = [d.demonstration for d in generated(seed) if family in (None, d.family)]
    if timing == "recorded":
        return demos
    if timing != "samples":
        raise DemonstrationError(f"handover: unknown timing {timing!r}; valid timings: recorded, samples")
    phase = np.linspace(0.0, 1.0, int(round(np.mean([len(d) for d in demos]))))
    return [
        Demonstration.from_positions(
            d.name,
            at_phase(d.human_positions, phase),
            at_phase(d.robot_positions, phase),
            d.period,
            d.human_axes,
            d.joint_names,
            d.task,
        )
        for d in demos
    ]


def load_spec(spec: str, timing: str = "recorded") -> list[Demonstration]:
    """A pair-like spec ``"handover:FAMILY"`` or ``"handover:all"`` (the three families in one set)."""
    if not spec.startswith(PREFIX):
        raise DemonstrationError(f"handover spec {spec!r}: expected one of {', '.join(SPECS)}")
    family = spec[len(PREFIX) :]
    return load_handover(None if family == ALL else family, timing=timing)
