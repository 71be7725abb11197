"""hdb_synthesiser: the newest robot path becomes a DMP trajectory from the robot's current joints.

A path stamped more than ``max_path_age`` from now is refused (counted). Otherwise the trajectory
keeps the path's stamp, which a controller reads ``time_from_start`` from. The joints are read from
``joint_states`` by name and moved on with their velocities (the state is up to one joint-state
period old; a velocity over its limit is clipped, or refused, by ``limit_mode``) to the stamp, and
the trajectory starts there at 0, when that is at most ``max_extrapolation`` ago; a later path's
trajectory starts now, at the joints moved on to now, on the part of the path still ahead: from 0
its motion would be behind it on arrival and the robot would jump. Each point of a path is reached
at the stamp plus its ``time_from_start``, as joint_trajectory_controller runs it: a path whose
first point's is later is planned from now (at the joints moved on to now, even within
``max_extrapolation``: from the stamp, part of the way to that point would be gone on arrival), the
trajectory going from the joints to that point by then and following the path from there
(``planning.plan_from``: a minimum-jerk approach when it is due ``SETTLE`` s or more ahead, later
only when the speed limits need longer, ``limit_mode`` clamp, or refused naming the approach,
refuse; one DMP through the path when it is due sooner). A negative ``time_from_start`` is refused
as malformed. No trajectory is made from an unknown start: without joint states, with a stale one
(older than ``max_joint_state_age`` since it arrived, or since its stamp when that reads this node's
clock) or one lacking the path's joints, the path is dropped and the reason logged (throttled) and
counted on ``/diagnostics``. Every trajectory is made safe (``live.safety``: within the joint
limits, clamped or refused by ``limit_mode``; no NaN; strictly increasing time; at rest at the end;
a first point within ``max_start_step`` of the joints) and checked as joint_trajectory_controller
checks it before it is sent on ``joint_trajectory``.

Newest wins: paths are taken by a worker thread from a one-item slot, so when synthesis falls
behind the paths in between are superseded (counted) instead of queueing up latency.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from hdb_collab.live.accounting import synthesiser_line
from hdb_collab.live.controller import JointLimits
from hdb_collab.live.conversions import (
    NS,
    ConversionError,
    decode_joint_trajectory,
    encode_joint_trajectory,
)
from hdb_collab.live.joint_states import JointStates
from hdb_collab.live.latency import StageTimes
from hdb_collab.live.planning import (
    DEFAULT_OUTPUT_PERIOD,
    MAX_TRAJECTORY_POINTS,
    PathError,
    PlanningError,
    plan_from,
    robot_path,
)
from hdb_collab.live.safety import (
    SafetyConfig,
    UnsafeStart,
    UnsafeTrajectory,
    make_safe,
    start_state,
    unlimited_speeds,
    unnamed_joints,
)
from hdb_collab.live.worker import LatestSlot, LatestWorker
from hdb_collab.nodes.common import (
    DIAGNOSTICS_QOS,
    OK,
    REALTIME_PARAMETERS,
    STREAM_QOS,
    THROTTLE,
    WARN,
    check_node_arguments,
    check_timer_period,
    declare,
    declare_realtime_settings,
    diagnostic_status,
    guard_parameters,
    now_ns,
    publish_diagnostics,
    published,
    sensor_qos,
    spin,
    status_name,
    take_joint_state,
)

HOLD = 0.2  # a trajectory lasts at least this long (s) beyond now, held at its goal: it does not end in the past
# Seconds within which a joint state's stamp and its arrival agree when both read one clock; stamps
# further off (a bag replayed without --restamp, another machine's clock) are not used for its age.
CLOCK_AGREEMENT = 10.0
CLOCK_POLL = 0.01  # seconds between looks at a sim-time clock that has not started
PARAMETERS = (
    "output_period",
    "min_publish_period",
    "limit_joint_names",
    "position_min",
    "position_max",
    "max_velocity",
    "limit_mode",
    "max_start_step",
    "use_joint_velocities",
    "max_extrapolation",
    "max_joint_state_age",
    "max_path_duration",
    "max_path_age",
    "diagnostics_period",
)
STATIC = ("diagnostics_period",)


class NoStart(ValueError):
    """The robot's current joints are not known well enough to start a trajectory from them."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Settings:
    """The parameters a path is synthesised with, taken whole once a path: a change of several at once
    (a shorter ``max_path_duration`` and a finer ``output_period``) never plans one path with a mix."""

    safety: SafetyConfig
    output_period: float
    min_publish_period: float
    use_joint_velocities: bool
    max_extrapolation: float
    max_joint_state_age: float
    max_path_duration: float
    max_path_age: float


def check_parameters(values: dict[str, object]) -> Settings:
    """The settings, once every parameter is usable (``ValueError`` says which is not)."""
    for name in ("output_period", "max_joint_state_age", "max_path_duration", "max_path_age"):
        if not (np.isfinite(values[name]) and values[name] > 0):
            raise ValueError(f"{name} must be positive, got {values[name]}")
    check_timer_period("diagnostics_period", values["diagnostics_period"])
    for name in ("min_publish_period", "max_extrapolation"):
        if not (np.isfinite(values[name]) and values[name] >= 0):
            raise ValueError(f"{name} must be finite and non-negative, got {values[name]}")
    points = values["max_path_duration"] / values["output_period"]
    if points > MAX_TRAJECTORY_POINTS:
        raise ValueError(
            f"max_path_duration / output_period allows {points:.0f} points a trajectory, more than "
            f"{MAX_TRAJECTORY_POINTS}: raise output_period or lower max_path_duration"
        )
    try:
        limits = JointLimits(
            joint_names=tuple(values["limit_joint_names"]),
            position_min=tuple(values["position_min"]),
            position_max=tuple(values["position_max"]),
            max_velocity=tuple(values["max_velocity"]),
        )
        safety = SafetyConfig(limits=limits, mode=values["limit_mode"], max_start_step=values["max_start_step"])
    except ValueError as error:
        raise ValueError(f"joint limits: {error}") from None
    return Settings(
        safety=safety,
        output_period=values["output_period"],
        min_publish_period=values["min_publish_period"],
        use_joint_velocities=values["use_joint_velocities"],
        max_extrapolation=values["max_extrapolation"],
        max_joint_state_age=values["max_joint_state_age"],
        max_path_duration=values["max_path_duration"],
        max_path_age=values["max_path_age"],
    )


class SynthesiserNode(Node):
    def __init__(self, start_worker: bool = True, **node_options: object) -> None:
        super().__init__("hdb_synthesiser", **node_options)
        declare_realtime_settings(self)
        declare(self, "output_period", DEFAULT_OUTPUT_PERIOD, "seconds between trajectory points")
        declare(self, "min_publish_period", 0.0, "at most one trajectory per this many seconds (0: one per path)")
        declare(self, "limit_joint_names", ["*"], "joints the limits apply to; * = any other")
        declare(self, "position_min", [-np.inf], "lower position bound per limit joint")
        declare(self, "position_max", [np.inf], "upper position bound per limit joint")
        declare(self, "max_velocity", [np.inf], "speed limit per limit joint")
        declare(self, "limit_mode", "clamp", "a trajectory outside the limits: clamp (slow down, clip) or refuse")
        declare(self, "max_start_step", 0.1, "largest allowed jump of the first point from the joints, per joint")
        declare(self, "use_joint_velocities", True, "start the DMP at the robot's velocity")
        declare(self, "max_extrapolation", 0.1, "longest time (s) the joint state is moved on to now")
        declare(self, "max_joint_state_age", 0.5, "seconds after which a joint state is stale: no trajectory")
        declare(self, "max_path_duration", 60.0, "seconds from a path's stamp to its end; longer: refused as malformed")
        declare(self, "max_path_age", 1.0, "seconds a path's stamp may be from now (before or after); further: refused")
        diagnostics_period = declare(self, "diagnostics_period", 1.0, "seconds between /diagnostics messages")
        self.settings: Settings = guard_parameters(self, PARAMETERS, check_parameters, self.apply_parameters, STATIC)
        self.warn_unlimited_speeds()

        self.publisher = self.create_publisher(JointTrajectory, "joint_trajectory", STREAM_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.create_subscription(JointTrajectory, "hdb/robot_path", self.on_path, STREAM_QOS, raw=True)
        self.create_subscription(JointState, "joint_states", self.on_joint_state, sensor_qos(10))
        self.create_timer(diagnostics_period, self.publish_diagnostics)
        self.joint_states = JointStates()  # each joint's newest value, from every publisher
        self.published = self.rejected = self.malformed = self.too_old = self.clipped = self.joint_states_rejected = 0
        self.unsent = 0  # paths the shutdown caught: their publish refused, or left in the slot
        self.no_start: dict[str, int] = {}
        self.last_problem = ""
        self.refusing = ""  # why the newest path had no start ("" once a trajectory went out)
        self.unnamed_warned: tuple[JointLimits | None, set[str]] = (None, set())  # the limits, joints said
        self.slot = LatestSlot()
        self.stage_times = StageTimes()  # of the trajectories published
        self.worker = LatestWorker(
            self.slot,
            self.synthesise,
            lambda: self.settings.min_publish_period,
            on_failure=lambda failure: self.get_logger().error(
                f"synthesis thread survived {failure} (a bug: the path is lost)", throttle_duration_sec=THROTTLE
            ),
        )
        if start_worker:
            self.worker.start()
        settings = self.settings
        self.get_logger().info(
            f"ready: limits {settings.safety.limits}, limit_mode {settings.safety.mode}, "
            f"max_start_step {settings.safety.max_start_step}, max_joint_state_age {settings.max_joint_state_age} s, "
            f"max_path_age {settings.max_path_age} s"
        )

    def apply_parameters(self, settings: Settings, changed: set[str]) -> None:
        """Take the (checked) settings in one assignment: the worker reads them once a path."""
        self.settings = settings
        self.get_logger().info(f"parameters {sorted(changed)} changed")
        if changed & {"limit_joint_names", "max_velocity"}:
            self.warn_unlimited_speeds()
        if "min_publish_period" in changed:
            self.worker.wake()  # waiting out the old period, it would not see the new one

    def warn_unlimited_speeds(self) -> None:
        """Say once (at start, and when the limits change) which joints have no speed limit: their
        measured velocities move the start and the trajectory however large a spike in them is."""
        unlimited = unlimited_speeds(self.settings.safety.limits)
        if unlimited:
            self.get_logger().warning(
                f"no speed limit for {', '.join(unlimited)} ('*': any joint not named; max_velocity inf): "
                "a joint state's velocity is used as measured, and a spike in it moves the start and the "
                "trajectory with it (50 rad/s sent a path to 1 rad out to 4.6 rad); set max_velocity to "
                "the robot's limits"
            )

    def warn_unnamed_joints(self, names: list[str], limits: JointLimits) -> None:
        """Say once per joint (until the limits change) that a path's joint has no limit at all because
        ``limit_joint_names`` does not name it and has no ``*`` (the worker thread only)."""
        if self.unnamed_warned[0] != limits:
            self.unnamed_warned = (limits, set())
        warned = self.unnamed_warned[1]
        unnamed = [name for name in unnamed_joints(limits, names) if name not in warned]
        if unnamed:
            warned.update(unnamed)
            self.get_logger().warning(
                f"no limits for {', '.join(unnamed)}: not in limit_joint_names, which has no '*' entry; a joint "
                "state's velocity is used as measured, and a spike in it moves the start and the trajectory "
                "with it; name these joints or add '*'"
            )

    @property
    def superseded(self) -> int:
        return self.slot.superseded

    def on_joint_state(self, msg: JointState) -> None:
        problem = take_joint_state(self, self.joint_states, msg)
        if problem is not None:
            self.joint_states_rejected += 1
            self.last_problem = problem

    def on_path(self, data: bytes) -> None:
        self.slot.put(data)  # the worker takes the newest (decoded there: the executor only queues)

    def current_joints(self, names: list[str], stamp: int, settings: Settings) -> tuple[np.ndarray, np.ndarray | None]:
        """The robot's joints at ``stamp``: the newest joint state moved on with its velocities,
        within ``settings``' speed limits (``start_state``).

        Raises ``NoStart`` when there is no joint state, it is stale, lacks a joint, is not finite
        or gives no safe start.
        """
        if self.joint_states.newest_received_ns is None:
            raise NoStart("missing", "no joint_states received yet")
        try:
            state = self.joint_states.reading(names)
        except ConversionError as error:
            raise NoStart("joints missing", f"joint_states does not give the path's joints: {error}") from None
        now, stamps, received = now_ns(self), state.stamps_ns, state.received_ns
        # A state measured long ago is stale however late it arrived (a stalled process hands it on
        # late): judged by its stamp too, when the stamp is on this node's clock.
        by_stamp = (stamps != 0) & (np.abs(received - stamps) <= CLOCK_AGREEMENT * NS) & (stamps < received)
        ages = (now - np.where(by_stamp, stamps, received)) / NS
        oldest = int(np.argmax(ages))
        if ages[oldest] > settings.max_joint_state_age:
            since = "was stamped" if by_stamp[oldest] else "arrived"
            raise NoStart(
                "stale",
                f"joint_states is stale: {names[oldest]}'s newest {since} {ages[oldest]:.2f} s ago "
                f"(max_joint_state_age {settings.max_joint_state_age})",
            )
        positions, velocities = state.positions, state.velocities
        if not np.all(np.isfinite(positions)):
            raise NoStart("not finite", f"joint_states has non-finite positions {positions.tolist()} for {names}")
        limit = settings.max_extrapolation
        ahead = np.where((stamps != 0) & (stamp != 0), np.clip((stamp - stamps) / NS, -limit, limit), 0.0)
        try:
            positions, velocities, clipped = start_state(names, positions, velocities, ahead, settings.safety)
        except UnsafeStart as error:
            raise NoStart("unsafe", f"joint_states gives no safe start: {error}") from None
        if clipped:
            self.clipped += 1
            self.last_problem = f"joint_states gives {clipped}: clipped (limit_mode clamp)"
            self.get_logger().warning(self.last_problem, throttle_duration_sec=THROTTLE)
        return positions, velocities if settings.use_joint_velocities else None

    def wait_for_clock(self) -> bool:
        """On sim time, wait for the first /clock; False if the node stops first.

        Until then the clock reads 0: a path arriving first (a bag's first, before its /clock reached
        this node) was refused as 1.7e9 s ahead of the clock.
        """
        clock = self.get_clock()
        while clock.ros_time_is_active and clock.now().nanoseconds == 0:
            if self.worker.stopping or not self.context.ok():
                return False
            time.sleep(CLOCK_POLL)
        return True

    def refuse(self, reason: str, kind: str) -> None:
        self.no_start[kind] = self.no_start.get(kind, 0) + 1
        self.last_problem = self.refusing = reason
        self.get_logger().warning(f"hdb/robot_path not synthesised: {reason}", throttle_duration_sec=THROTTLE)

    def synthesise(self, data: bytes) -> None:
        """One path (CDR bytes) to one trajectory, or a logged reason why not (the worker thread)."""
        started = time.monotonic_ns()
        waited = self.slot.waited
        log = self.get_logger()
        settings = self.settings
        safety = settings.safety
        try:
            msg = decode_joint_trajectory(data)
            names = msg.joint_names
            path, delay = robot_path(names, msg.times, msg.positions, settings.max_path_duration)
        except (ConversionError, PathError, ValueError) as error:
            self.malformed += 1
            self.last_problem = f"the path is malformed: {error}"
            log.warning(f"hdb/robot_path not synthesised: {self.last_problem}", throttle_duration_sec=THROTTLE)
            return
        self.warn_unnamed_joints(names, safety.limits)
        if not self.wait_for_clock():
            self.refuse("use_sim_time is true and no /clock came: the path's age is unknown", "no clock")
            return
        # The controller reads time_from_start from the stamp: what make_safe checks must be what the
        # robot runs from the moment the trajectory arrives.
        stamp = msg.stamp_ns
        elapsed = (now_ns(self) - stamp) / NS if stamp != 0 else 0.0
        if abs(elapsed) > settings.max_path_age:
            self.too_old += 1
            when = f"{elapsed:.3f} s ago" if elapsed > 0 else f"{-elapsed:.3f} s ahead of this node's clock"
            self.last_problem = f"the path was stamped {when} (max_path_age {settings.max_path_age} s)"
            log.warning(f"hdb/robot_path not synthesised: {self.last_problem}", throttle_duration_sec=THROTTLE)
            return
        # Joints the joint state can be moved on to the stamp (``max_extrapolation``): planned on the
        # stamp's clock from 0, the few ms gone skipped by the controller; a later path from now.
        # Both are what the robot runs; the first followed the left-out demonstration better live
        # (make demo: executed MSE 5.3-5.7 in four runs, against 6.4-6.7 in five from now). Either
        # reaches a first point due ``delay`` after the stamp then, from the joints it starts at. A
        # path whose first point is due later is planned from now even then: planned from the stamp,
        # the way to that point would be partly gone on arrival and the robot jump along it.
        since = max(elapsed, 0.0) if delay > 0 or elapsed > settings.max_extrapolation else 0.0
        try:
            current, velocity = self.current_joints(names, stamp + round(since * NS) if stamp != 0 else 0, settings)
        except NoStart as error:
            self.refuse(str(error), error.kind)
            return
        try:
            # Held long enough not to end in the past on arrival; make_safe checks the hold too.
            hold = elapsed - since + HOLD if stamp != 0 else 0.0
            trajectory = plan_from(path, since, names, current, velocity, settings.output_period, hold, delay, safety)
            trajectory = make_safe(trajectory, names, current, safety)
        except (PlanningError, UnsafeTrajectory) as error:
            self.rejected += 1
            self.last_problem = str(error)
            log.error(f"trajectory not sent: {error}", throttle_duration_sec=THROTTLE)
            return
        times, positions, velocities = trajectory.times, trajectory.positions, trajectory.velocities
        # Serialised directly: no Python object per point.
        if not published(
            self, self.publisher, encode_joint_trajectory(stamp, msg.frame_id, names, times, positions, velocities)
        ):
            self.unsent += 1  # Ctrl-C shut the context down while this path was being synthesised
            return
        self.published += 1
        self.refusing = ""
        computed = (time.monotonic_ns() - started) / 1e9
        self.stage_times.add(queue_wait=waited, compute=computed, in_node=waited + computed)

    def publish_diagnostics(self) -> None:
        settings = self.settings
        state = "no joint_states yet"
        newest = self.joint_states.newest_received_ns
        if newest is not None:
            state = f"newest {(now_ns(self) - newest) / NS:.2f} s ago"
        fresh = newest is not None and (now_ns(self) - newest) / NS <= settings.max_joint_state_age
        level, message = (OK, "synthesising") if fresh else (WARN, f"no trajectory from an unknown start: {state}")
        if fresh and self.refusing:  # fresh joint states, but lacking the path's joints, NaN or unsafe
            level, message = WARN, f"no trajectory from an unknown start: {self.refusing}"
        if level == OK and self.worker.failed:
            level = WARN
            message = f"the synthesis thread {self.worker.survived}"
        values = {
            "paths_received": self.slot.received,
            "trajectories_published": self.published,
            "superseded_newest_wins": self.superseded,
            "refused_unsafe": self.rejected,
            "malformed_paths": self.malformed,
            "paths_too_old": self.too_old,
            "unsent_shutting_down": self.unsent,
            "start_velocities_clipped": self.clipped,
            "joint_states_rejected": self.joint_states_rejected,
            **{f"no_start_{kind.replace(' ', '_')}": count for kind, count in sorted(self.no_start.items())},
            "joint_state": state,
            "limit_mode": settings.safety.mode,
            "max_start_step": settings.safety.max_start_step,
            "last_problem": self.last_problem,
            "worker_failures": self.worker.failed,
            **self.stage_times.summary(),
        }
        publish_diagnostics(self, self.diagnostics_pub, [diagnostic_status(status_name(self), level, message, values)])

    def destroy_node(self) -> None:
        self.worker.stop()
        if self.slot.take(0.0) is not None:  # stopped (joined) before it took this path
            self.unsent += 1
        self.get_logger().info(
            synthesiser_line(
                received=self.slot.received,
                published=self.published,
                rejected=self.rejected,
                superseded=self.superseded,
                no_start=sum(self.no_start.values()),
                too_old=self.too_old,
                malformed=self.malformed,
                unsent=self.unsent,
            )
        )
        if self.worker.failed:
            self.get_logger().error(f"the synthesis thread {self.worker.survived}")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    check_node_arguments("hdb_synthesiser", __doc__, PARAMETERS + REALTIME_PARAMETERS, args)
    return spin(SynthesiserNode, args, "hdb_synthesiser")


if __name__ == "__main__":
    sys.exit(main())
