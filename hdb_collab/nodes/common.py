"""What every node shares: parameter declaration, QoS profiles, clock helpers and the main idiom."""

from __future__ import annotations

import argparse
import array
import gc
import os
import re
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.time_source import USE_SIM_TIME_NAME
from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState

from hdb_collab.core.stop_signals import stop_on_signals
from hdb_collab.live.conversions import ConversionError, stamp_ns
from hdb_collab.live.joint_states import JointStates
from hdb_collab.live.scheduling import (
    check_cpu_latency,
    check_priority,
    hold_cpu_latency,
    use_realtime_priority,
)

THROTTLE = 2.0  # seconds between repeats of a per-message warning
SIGNAL_CHECK = 0.2  # seconds: the longest a spinning node takes to act on SIGINT or SIGTERM

# State a late joiner needs (the model in use): like /tf_static.
MODEL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Paths and trajectories: one per window update, none dropped while a starved consumer (a busy
# machine) catches up; 500 is almost 2 s of updates at a 3.7 ms period, a few hundred kB.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500, reliability=ReliabilityPolicy.RELIABLE)
# A controller takes the newest command only (joint_trajectory_controller keeps one in a realtime
# buffer): a command that arrives while one waits replaces it instead of queueing behind it.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
# /diagnostics, as diagnostic_updater publishes it (reliable, volatile).
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
# Robot state, as joint_state_broadcaster publishes it.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def sensor_qos(depth: int = 5) -> QoSProfile:
    """Best effort, so best-effort and reliable publishers both match; ``depth`` absorbs bursts."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=qos_profile_sensor_data.reliability,
        durability=qos_profile_sensor_data.durability,
    )


# An integer given for a floating-point parameter, and the type it is read as.
_WIDENED = {
    (Parameter.Type.INTEGER, Parameter.Type.DOUBLE): float,
    (Parameter.Type.INTEGER_ARRAY, Parameter.Type.DOUBLE_ARRAY): lambda values: [float(v) for v in values],
}
_ARRAYS = {
    Parameter.Type.BYTE_ARRAY,
    Parameter.Type.BOOL_ARRAY,
    Parameter.Type.INTEGER_ARRAY,
    Parameter.Type.DOUBLE_ARRAY,
    Parameter.Type.STRING_ARRAY,
}


def declare(node: Node, name: str, default: object, description: str, read_only: bool = False) -> object:
    """Declare one parameter with its default and description; returns its value.

    ROS refuses ``-p hold_duration:=2`` (or ``max_velocity:=[1, 2]``) for a floating-point
    parameter as the wrong type; here an integer given for one, at start or at runtime, is read as
    the float it names. ``[]`` for a list parameter is its empty list: rcl reads ``-p x:=[]`` (or
    ``x: []`` in a params file) as a parameter of no type, which left the parameter unset ("The
    parameter ... is not initialized"; ``None`` for the builder); at runtime an empty list of any
    type (rclpy sends ``[]`` as a byte array) is the parameter's. ``[]`` for any other parameter is
    refused with a reason naming the type it takes: at start ``ValueError`` (the same "not
    initialized" before), at runtime the set (rclpy's "Wrong parameter type, expected
    'Type.INTEGER' got 'Type.BYTE_ARRAY'" before, naming neither the parameter nor the value). The
    same holds for the parameters rclpy declares itself (``use_sim_time``): at runtime through the
    callbacks added here, at start through ``spin`` (``parameter_refusal``).
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if not hasattr(node, "_hdb_widens_integers"):
        node._hdb_widens_integers = True
        node.add_pre_set_parameters_callback(lambda parameters: [_as_declared(node, p) for p in parameters])
        node.add_on_set_parameters_callback(lambda parameters: _refuse_empty_lists(node, parameters))
    kind = Parameter.Type.from_parameter_value(default)
    override = node._parameter_overrides.get(name)  # rclpy's own record (as in warn_unknown_parameters)
    if override is not None and override.type_ == Parameter.Type.NOT_SET and kind not in _ARRAYS:
        raise ValueError(_not_a_list(name, kind, default))
    if override is not None and override.type_ == Parameter.Type.NOT_SET:
        # Declared with its type and no value, then set: rclpy's declare takes the type of a value
        # given, and an empty list's is a byte array.
        node.declare_parameter(name, kind, descriptor)
        (result,) = node.set_parameters([Parameter(name, kind, [])])
        if not result.successful:
            raise ValueError(f"{name}: [] not taken: {result.reason}")
        return node.get_parameter(name).value
    widen = None if override is None else _WIDENED.get((override.type_, kind))
    if widen is None:
        return node.declare_parameter(name, default, descriptor).value
    return node.declare_parameter(name, widen(override.value), descriptor, ignore_override=True).value


# What a parameter that is no list takes, in the words of the refusal of ``[]`` for it.
_SCALARS = {
    Parameter.Type.BOOL: "a boolean",
    Parameter.Type.INTEGER: "an integer",
    Parameter.Type.DOUBLE: "a floating-point number",
    Parameter.Type.STRING: "a string",
}


def _not_a_list(name: str, kind: Parameter.Type, example: object) -> str:
    return f"{name} takes {_SCALARS[kind]} (like {example!r}), not a list: got []"


# The parameters rclpy declares itself as it makes a node, before the node's first line (and so before
# ``declare``), with their defaults.
_RCLPY_PARAMETERS = {USE_SIM_TIME_NAME: False, START_TYPE_DESCRIPTION_SERVICE_PARAM: True}


def parameter_refusal(error: Exception) -> str:
    """What to say of ``error``, which ended the making of a node: for ``[]`` given to a parameter rclpy
    declares itself (``-p use_sim_time:=[]``), the refusal ``declare`` gives for the node's own; rclpy
    reads it as a parameter of no type and raised "The parameter 'use_sim_time' is not initialized"."""
    for name, default in _RCLPY_PARAMETERS.items():
        if str(error) == str(ParameterUninitializedException(name)):
            return _not_a_list(name, Parameter.Type.from_parameter_value(default), default)
    return str(error)


class _EmptyListRefused(Parameter):
    """``[]`` set for a parameter that is no list, as the parameter's value now: rclpy checks the type
    before any on-set callback, in its own words, so the set is refused by ``_refuse_empty_lists``
    with ``reason`` instead."""

    def __init__(self, current: Parameter) -> None:
        super().__init__(current.name, current.type_, current.value)
        self.reason = _not_a_list(current.name, current.type_, current.value)


def _refuse_empty_lists(node: Node, parameters: list[Parameter]) -> SetParametersResult:
    reasons = [p.reason for p in parameters if isinstance(p, _EmptyListRefused)]
    if not reasons:
        return SetParametersResult(successful=True)
    reason = "; ".join(reasons)
    node.get_logger().warning(f"parameter change refused: {reason}")
    return SetParametersResult(successful=False, reason=reason)


def _as_declared(node: Node, parameter: Parameter) -> Parameter:
    """``parameter`` as the type it was declared with: an integer for a floating-point one as that
    float, an empty array of another type (``[]``, whose type nothing tells) as an empty one of it,
    and for a parameter that is no list as one to refuse (``_EmptyListRefused``)."""
    if not node.has_parameter(parameter.name):
        return parameter
    declared = Parameter.Type(node.describe_parameter(parameter.name).type)
    empty = parameter.type_ in _ARRAYS and len(parameter.value) == 0
    if parameter.type_ != declared and declared in _ARRAYS and empty:
        return Parameter(parameter.name, declared, [])
    if declared in _SCALARS and empty:
        return _EmptyListRefused(node.get_parameter(parameter.name))
    widen = _WIDENED.get((parameter.type_, declared))
    return parameter if widen is None else Parameter(parameter.name, value=widen(parameter.value))


# A timer's period, in seconds. rcl keeps it in int64 nanoseconds, 292 years at most (rclpy's
# create_timer raised a TypeError traceback past that: diagnostics_period 1e12, a sim robot rate of
# 1e-12); the bounds are much narrower. Under 1 ms a timer takes the executor's thread, which also
# takes the node's messages, more and more of the time: the sim robot used 11 % of a core at 100 Hz,
# 23 % at 1 kHz and all of it at rate 1e9. No real arm's controller exchanges states or commands
# faster than 1 kHz (Franka's; UR's 500 Hz, ros2_control's default 100 Hz). Over a day, a period is
# no status or joint-state rate but a slip of the exponent.
MIN_TIMER_PERIOD = 1e-3
MAX_TIMER_PERIOD = 86400.0


def check_timer_period(name: str, period: float) -> float:
    """``period`` (s) as a float if a timer can run at it (1 ms to one day); ``ValueError`` if not (NaN too)."""
    if not MIN_TIMER_PERIOD <= period <= MAX_TIMER_PERIOD:
        raise ValueError(
            f"{name} must be between {MIN_TIMER_PERIOD:g} s and {MAX_TIMER_PERIOD:g} s (1 ms to one day), got {period}"
        )
    return float(period)


def check_timer_rate(name: str, rate: float) -> float:
    """``rate`` (Hz) as a float if a timer can run at it (once a day to 1 kHz); ``ValueError`` if not (NaN too)."""
    if not 1.0 / MAX_TIMER_PERIOD <= rate <= 1.0 / MIN_TIMER_PERIOD:
        raise ValueError(
            f"{name} must be between 1/{MAX_TIMER_PERIOD:g} Hz (one a day) and {1.0 / MIN_TIMER_PERIOD:g} Hz "
            f"(one a millisecond), got {rate}"
        )
    return float(rate)


REALTIME_PARAMETERS = ("realtime_priority", "cpu_dma_latency")  # a live node's, beside its own


def declare_realtime_settings(node: Node) -> None:
    """Declare ``REALTIME_PARAMETERS`` (read only: ``spin`` applies them once)."""
    priority = declare(
        node,
        "realtime_priority",
        0,
        "SCHED_FIFO priority of the node's threads (1-99; needs CAP_SYS_NICE); 0: normal scheduling",
        read_only=True,
    )
    latency = declare(
        node,
        "cpu_dma_latency",
        -1,
        "while the node runs, every CPU wakes within this many microseconds (0: CPUs never sleep "
        "deeper than polling; /dev/cpu_dma_latency, needs root); -1: the system's setting",
        read_only=True,
    )
    check_priority(priority)
    check_cpu_latency(latency)


def apply_realtime_settings(node: Node) -> int | None:
    """Apply the node's real-time settings; what is refused is said once, and the node goes on.

    Returns the descriptor that holds the CPU wake-up request (close it to release it), if any.
    """
    if not node.has_parameter("realtime_priority"):
        return None
    log = node.get_logger()
    priority, latency = (node.get_parameter(name).value for name in REALTIME_PARAMETERS)
    if priority:
        count, problems = use_realtime_priority(priority)
        if problems:
            log.warning(
                f"realtime_priority {priority} refused for {len(problems)} of {count} threads, which keep normal "
                f"scheduling ({problems[0]}): it needs CAP_SYS_NICE or an rtprio limit"
            )
        else:
            log.info(f"SCHED_FIFO priority {priority} on all {count} threads")
    try:
        held = hold_cpu_latency(latency)
    except OSError as error:
        log.warning(
            f"cpu_dma_latency {latency} refused ({error.strerror or error}): the CPUs keep the system's setting"
        )
        return None
    if held is not None:
        log.info(f"every CPU wakes within {latency} us while the node runs")
    return held


def tool_arguments(parser: argparse.ArgumentParser, argv: Sequence[str]) -> list[str]:
    """A command-line tool's own arguments (the program name dropped), with the ROS arguments
    (``--ros-args ... [--]``) removed; ROS arguments rclpy cannot read, or a tool option among them,
    are a usage error (exit 2) naming them, not rclpy's ``UnknownROSArgsError`` traceback."""
    try:
        return remove_ros_args(list(argv))[1:]
    except RuntimeError as error:  # rclpy's UnknownROSArgsError
        parser.error(f"unknown ROS arguments {error}: the tool's options go before --ros-args, or after a closing --")


def check_node_arguments(name: str, doc: str, parameters: Sequence[str], args: list[str] | None = None) -> None:
    """A node's own command line: ``--help`` prints what it does and its parameters (exit 0), and any
    other argument outside ``--ros-args`` is a usage error (exit 2). Both had started the node, which
    then ran on its defaults (``hdb_recogniser --window 5`` ignored the 5 without a word)."""
    parser = argparse.ArgumentParser(
        prog=name,
        usage=f"{name} [--ros-args [-p NAME:=VALUE ...] [--params-file FILE]]",
        description=doc.split("\n\n")[0],
        epilog=f"parameters (defaults in config/{name}.yaml; the README's 'ROS 2 nodes' says what each does): "
        + ", ".join(parameters),
    )
    try:
        own = remove_ros_args(list(sys.argv if args is None else args))[1:]
    except RuntimeError:
        return  # ROS arguments rcl cannot read: ``init`` names them, as it does for every node
    parser.parse_args(own)


def params_files(args: Sequence[str]) -> list[str]:
    """The files of every ``--params-file`` among the ROS arguments of a command line."""
    files, ros, rest = [], False, iter(args)
    for arg in rest:
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg == "--params-file":
            files.append(next(rest, ""))
    return files


def params_sections(tree: object, prefix: str = "") -> Iterator[str]:
    """The node names a params file gives parameters to (nested keys are namespaces, as rcl reads them)."""
    if not isinstance(tree, dict):
        return
    for key, value in tree.items():
        if not isinstance(value, dict):
            continue
        name = f"{prefix}/{str(key).strip('/')}"
        if "ros__parameters" in value:
            yield name
        else:
            yield from params_sections(value, name)


def section_applies(section: str, fully_qualified_name: str) -> bool:
    """Whether a params file's section applies to a node, by rcl's wildcards (``/**``: any tokens, ``/*``: one)."""
    tokens = {"**": "(/[^/]+)*", "*": "/[^/]+"}
    pattern = "".join(tokens.get(part, "/" + re.escape(part)) for part in section.strip("/").split("/"))
    return re.fullmatch(pattern, fully_qualified_name) is not None


def warn_unmatched_params_files(node: Node, args: Sequence[str]) -> list[str]:
    """Say which ``--params-file`` has no section for ``node``; returns them.

    ROS ignores such a file without a word: a node renamed (``-r __node:=left``) or put in a
    namespace the file's keys do not match runs on its defaults.
    """
    name, unmatched = node.get_fully_qualified_name(), []
    for path in params_files(args):
        try:
            with open(path) as file:
                sections = list(params_sections(yaml.safe_load(file)))
        except (OSError, yaml.YAMLError):
            continue  # rcl read it, or refused it itself
        if sections and not any(section_applies(section, name) for section in sections):
            unmatched.append(path)
            node.get_logger().warning(
                f"--params-file {path} sets nothing for {name}: it has sections for {', '.join(sections)} only "
                f"(one for this node is keyed /**/{node.get_name()} or {name})"
            )
    return unmatched


def warn_unknown_parameters(node: Node, args: Sequence[str] | None = None) -> list[str]:
    """Say which overrides (``-p``, a params file) name no parameter of ``node``; returns them.

    ROS keeps an override for a parameter nobody declares and says nothing: a typo, or a parameter
    since renamed, would silently leave the default in force. Call once every parameter is declared.
    A params file with no section for the node is named too (``warn_unmatched_params_files``,
    ``args``: the command line, ``sys.argv`` if not given).
    """
    warn_unmatched_params_files(node, sys.argv if args is None else args)
    overrides = node._parameter_overrides  # rclpy's own record of them; no public reader exists
    unknown = sorted(name for name in overrides if not node.has_parameter(name))
    if unknown:
        known = ", ".join(sorted(node.list_parameters([], 0).names))
        node.get_logger().warning(
            f"ignored parameter(s) {', '.join(unknown)}: {node.get_name()} has no such parameter (it has: {known})"
        )
    return unknown


def _by_content(value: object) -> object:
    """A parameter value as compared: an array as a list of its items.

    Over the parameter service a double array arrives as ``array.array('d', ...)``, which is never
    equal to the list declared (``array('d', [0.0]) != [0.0]``).
    """
    return list(value) if isinstance(value, (list, tuple, array.array)) else value


def guard_parameters(
    node: Node,
    names: Iterable[str],
    check: Callable[[dict[str, object]], object],
    apply: Callable[[object, set[str]], None] | None = None,
    static: Iterable[str] = (),
) -> object:
    """Check ``names`` now and on every change; returns what ``check`` made of the start values.

    ``check(values)`` gets every guarded parameter (proposed values over current ones) and raises
    ``ValueError`` with the reason when they are not usable: at start that ends the node (the
    reason is logged as fatal); at runtime the change is refused with that reason, through the
    parameter service, and nothing changes. ``static`` parameters only take effect at start: a
    runtime change to them is refused; setting the value they have is no change (arrays compared
    item by item). After an accepted change ``apply(checked, changed)`` is called with what
    ``check`` returned for it and the names that changed. It is not checked again: what the check
    reads may change in between (the recogniser's model, swapped in by its worker), and a second
    check raising there reached ``spin`` through the parameter service, which ended the node as if
    started with a bad parameter. An ``apply`` that fails is logged; the node keeps running.
    """
    names, static = list(names), set(static)
    accepted = threading.local()  # on_set's result, for the after_set of the same change (same thread, next)

    def values(overrides: dict[str, object]) -> dict[str, object]:
        return {name: node.get_parameter(name).value for name in names} | overrides

    def on_set(parameters: list) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters if p.name in names}
        if not proposed:
            return SetParametersResult(successful=True)
        fixed = sorted(
            name
            for name in proposed
            if name in static and _by_content(proposed[name]) != _by_content(node.get_parameter(name).value)
        )
        if fixed:
            reason = f"{', '.join(fixed)} only take(s) effect at start: restart {node.get_name()} to change it"
            node.get_logger().warning(f"parameter change refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        try:
            accepted.checked = check(values(proposed))
        except ValueError as error:
            node.get_logger().warning(f"parameter change {sorted(proposed)} refused: {error}")
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def after_set(parameters: list) -> None:
        changed = {p.name for p in parameters if p.name in names}
        if not changed or apply is None:
            return
        try:
            apply(accepted.checked, changed)
        except Exception as error:  # noqa: BLE001 - raised here it reaches spin, which ends the node
            node.get_logger().error(
                f"parameter change {sorted(changed)} accepted but not applied: {type(error).__name__}: {error}; "
                f"{node.get_name()} keeps running"
            )

    checked = check(values({}))
    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(after_set)
    return checked


def status_name(node: Node) -> str:
    """A node's status name on ``/diagnostics``: its fully qualified name without the leading slash.

    ``hdb_recogniser`` as started; ``robot1/hdb_recogniser`` under ``-r __ns:=/robot1``, ``left`` under
    ``-r __node:=left``: every robot's nodes publish on the one absolute ``/diagnostics``, and a
    fixed name left a monitor unable to tell whose status it was.
    """
    return node.get_fully_qualified_name().lstrip("/")


def diagnostic_status(name: str, level: bytes, message: str, values: dict[str, object]) -> DiagnosticStatus:
    """One ``diagnostic_msgs/DiagnosticStatus``; values become key-value strings."""
    return DiagnosticStatus(
        level=level,
        name=name,
        message=message,
        hardware_id="",
        values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
    )


def published(node: Node, publisher: object, message: object) -> bool:
    """Publish ``message``; False if it could not be because the node is shutting down.

    A worker thread may be publishing when Ctrl-C invalidates the context: that message is simply
    not sent (the caller counts it); any other failure is raised.
    """
    try:
        publisher.publish(message)
    except Exception:  # rclpy's RCLError is not public
        if node.context.ok():
            raise
        return False
    return True


def publish_diagnostics(node: Node, publisher: object, statuses: list[DiagnosticStatus]) -> None:
    array = DiagnosticArray(status=statuses)
    array.header.stamp = node.get_clock().now().to_msg()
    published(node, publisher, array)


def now_ns(node: Node) -> int:
    return node.get_clock().now().nanoseconds


def take_joint_state(node: Node, joint_states: JointStates, msg: JointState) -> str | None:
    """Take ``msg`` into ``joint_states``; if it cannot be used, the reason (warned, throttled)."""
    try:
        joint_states.update(msg.name, msg.position, msg.velocity, stamp_ns(msg.header.stamp), now_ns(node))
    except ConversionError as error:
        problem = f"a joint_states message not used: {error}"
        node.get_logger().warning(problem, throttle_duration_sec=THROTTLE)
        return problem
    return None


def init(args: list[str] | None, name: str, signals: SignalHandlerOptions | None = None) -> bool:
    """``rclpy.init``; False (the reason logged as fatal, no traceback) for arguments rcl cannot parse."""
    try:
        rclpy.init(args=args, signal_handler_options=signals)
    except Exception as error:  # noqa: BLE001 - rcl's RCLError is not public; any failure here ends the node
        rclpy.logging.get_logger(name).fatal(f"cannot start: {error}")
        return False
    return True


class StartupStopped(Exception):
    """A stop signal came while the node was being made; it was not (``spin`` exits 0)."""


def spin(make_node: Callable[[], Node], args: list[str] | None = None, name: str = "hdb_collab") -> int:
    """The Jazzy main idiom: init, make the node, spin until Ctrl-C, SIGTERM or shutdown, clean up;
    ``name`` (the node's) is the logger of what ends it at start (a bad parameter).

    A live node's real-time settings (``declare_realtime_settings``) are applied once it is made,
    when all its threads exist; its CPU wake-up request ends with it.

    A stop signal is acted on by a timer of ``SIGNAL_CHECK`` s of the steady clock, between two
    callbacks: it fires even when nothing arrives, and when sim time stands still. What
    start-up made (imports, the node, its model: some 110 000 objects) is frozen out of the garbage
    collector, whose full collections over it stalled a node for 40-90 ms now and then
    (``bench/live.py``: a 51 and an 82 ms latency maximum in two runs without, 10-20 ms in three
    with).
    """
    if not init(args, name, SignalHandlerOptions.NO):
        return 1
    with stop_on_signals() as requested:

        def stop_if_requested() -> None:
            if requested.is_set():
                rclpy.try_shutdown()  # ends rclpy.spin

        node = held = None
        try:
            node = make_node()
            warn_unknown_parameters(node, args)
            held = apply_realtime_settings(node)
            gc.collect()
            gc.freeze()  # start-up's objects are never garbage: no collection need walk them again
            # On the steady clock: on the node's, under use_sim_time with no /clock (a bag not playing
            # yet, or over) it never fired, and SIGINT and SIGTERM left the node running.
            node.create_timer(SIGNAL_CHECK, stop_if_requested, clock=Clock(clock_type=ClockType.STEADY_TIME))
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException, StartupStopped):
            pass
        except (ValueError, ParameterException) as error:  # a bad parameter: said once, clearly
            rclpy.logging.get_logger(name).fatal(parameter_refusal(error))  # the node's name: it may not exist yet
            return 1
        except Exception:
            if rclpy.ok():
                raise
            # The context was shut down while a callback was running (its publish then fails): a normal
            # stop.
        finally:
            if node is not None:
                node.destroy_node()
            if held is not None:
                os.close(held)  # the CPUs back to the system's setting
            rclpy.try_shutdown()
    return 0
