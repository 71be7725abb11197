"""hdb_replay BAG: plays a bag into the graph at its recorded timing (there is no ``ros2 bag play``).

Each topic is published with the QoS recorded in the bag (adapted as ``ros2 bag play`` does),
after waiting up to ``--wait`` seconds until it has ``--subscribers`` subscribers (each change of a
topic's subscribers meanwhile is logged: ``/human/pose: 1 of 2 subscriber(s)``). ``--restamp``
moves each message's header stamp by (its publish time - its recorded time), so stamps read as
"now" at any ``--rate`` and a trajectory stamped from them is not in the past for a controller.
The publish time is the one scheduled (the playback start plus the recorded time since the bag's
start, divided by the rate): the stamps keep the recording's spacing, without the sleep's jitter.
``--clock HZ`` publishes ``/clock`` (rosgraph_msgs/Clock) at HZ, as ``ros2 bag play --clock`` does:
the bag's recorded time, running at ``--rate``, for nodes run with ``use_sim_time:=true``; the
stamps stay as recorded. Ctrl-C and SIGTERM stop the playback between two messages (exit 0).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from hdb_collab.bags import BagError, BagMessage, read_messages, read_topics, restamp
from hdb_collab.core.stop_signals import stop_on_signals
from hdb_collab.live.conversions import split_ns
from hdb_collab.nodes.common import SIGNAL_CHECK, init, now_ns, parameter_refusal, tool_arguments
from hdb_collab.nodes.qos_convert import adapted_profile

CLOCK_TOPIC = "/clock"
# As ros2 bag play publishes it (rclcpp::ClockQoS) and rclpy's TimeSource subscribes: the newest only.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
DEFAULT_CLOCK_RATE = 40.0  # Hz, ros2 bag play's own


def message_class(msgtype: str) -> type:
    """``pkg/msg/Name`` -> the rclpy message class."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class ReplayNode(Node):
    def __init__(self, bag: Path, topics: list[str] | None, clock: bool = False, loop: bool = False) -> None:
        super().__init__("hdb_replay")
        recorded = [t for t in read_topics(bag) if topics is None or t.name in topics]
        missing = sorted(set(topics or []) - {t.name for t in recorded})
        if missing:
            raise BagError(f"bag {bag} has no topic {missing}")
        if clock and any(t.name == CLOCK_TOPIC for t in recorded):
            raise BagError(f"bag {bag} has a {CLOCK_TOPIC} of its own: play it without --clock, or leave it out")
        self.messages: list[BagMessage] = read_messages(bag, [t.name for t in recorded])
        if not self.messages:  # with --loop, passes of nothing followed one another at full CPU
            asked = f" on {[t.name for t in recorded]}" if topics is not None else ""
            raise BagError(f"bag {bag} has no messages{asked} to play")
        if loop and self.messages[-1].timestamp == self.messages[0].timestamp:  # a pass would take no time
            raise BagError(f"bag {bag} spans no time (its messages share one stamp): it cannot be looped")
        self.publishers_ = {
            t.name: self.create_publisher(message_class(t.msgtype), t.name, adapted_profile(t.offered_qos))
            for t in recorded
        }
        if clock:
            self.publishers_[CLOCK_TOPIC] = self.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)

    def wait_for_subscribers(self, count: int, timeout: float, stopped: Callable[[], bool] = lambda: False) -> bool:
        """Wait until every topic has ``count`` subscribers (graph events only: no spinning needed).

        Says once what it waits for, then each change of a topic's subscribers while it waits (once a
        change, not once a poll): a wait that stays short shows on which topic, and by how many.
        """
        deadline = time.monotonic() + timeout
        told = False
        seen = {name: 0 for name in self.publishers_}
        while not stopped():
            now = {name: p.get_subscription_count() for name, p in self.publishers_.items()}
            waiting = [name for name, matched in now.items() if matched < count]
            if not waiting:
                return True
            if not told:  # else a wait, 10 s by default, printed nothing until it gave up
                told = True
                self.get_logger().info(
                    f"waiting up to {timeout:g} s for {count} subscriber(s) on each of {', '.join(self.publishers_)}"
                )
            for name, matched in now.items():
                if matched != seen[name]:
                    self.get_logger().info(f"{name}: {matched} of {count} subscriber(s)")
            seen = now
            if time.monotonic() > deadline:
                self.get_logger().warning(f"playing although {waiting} have fewer than {count} subscriber(s)")
                return False
            time.sleep(0.01)
        return False

    def play(
        self, rate: float, stamps: bool, clock_rate: float | None = None, stopped: Callable[[], bool] = lambda: False
    ) -> int:
        """Publish every message at its recorded time (divided by ``rate``), until ``stopped()``; returns the count.

        With ``stamps`` each message is restamped by its own (scheduled) publish time: one offset for
        the whole bag holds only at rate 1 (at rate 0.5 the stamps fell behind the clock by half the
        time played). With ``clock_rate`` the bag's time is published on ``/clock`` that many times a
        second of playback, from the first message's time on, until the last message is out.
        """
        if not self.messages:
            return 0
        bag_start = self.messages[0].timestamp
        wall_start, clock_start = time.monotonic(), now_ns(self)
        ticks = 0  # /clock messages published
        for sent, message in enumerate(self.messages):
            since_start = (message.timestamp - bag_start) / rate  # ns of playback
            due = wall_start + since_start / 1e9
            while clock_rate is not None and (tick := wall_start + ticks / clock_rate) <= due:
                if not self.sleep_until(tick, stopped):
                    return sent
                self.publish_clock(bag_start + round(ticks / clock_rate * rate * 1e9))
                ticks += 1
            if not self.sleep_until(due, stopped):
                return sent
            offset = clock_start + round(since_start) - message.timestamp if stamps else 0
            self.publishers_[message.topic].publish(restamp(message, offset))
        return len(self.messages)

    @staticmethod
    def sleep_until(when: float, stopped: Callable[[], bool]) -> bool:
        """Sleep until ``time.monotonic()`` reads ``when`` (at once if it has); False if ``stopped()`` first.

        In steps of at most ``SIGNAL_CHECK`` s: the stop signal's handler only records the request,
        and a sleep goes on after it.
        """
        while (delay := when - time.monotonic()) > 0 and not stopped():
            time.sleep(min(delay, SIGNAL_CHECK))
        return not stopped()

    def publish_clock(self, bag_time_ns: int) -> None:
        sec, nanosec = split_ns(bag_time_ns)
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = sec, nanosec
        self.publishers_[CLOCK_TOPIC].publish(clock)

    def drain(self, timeout: float = 5.0) -> None:
        """Give reliable subscribers the last messages before the publishers go away."""
        for publisher in self.publishers_.values():
            publisher.wait_for_all_acked(Duration(seconds=timeout))


def clock_rate_given(argv: list[str]) -> list[str]:
    """``argv`` with a bare ``--clock`` spelt ``--clock=<default rate>`` where the next argument is
    no number: argparse read the bag of ``hdb_replay --clock BAG`` as the rate and refused it."""
    out = list(argv)
    for i, arg in enumerate(out):
        if arg == "--clock" and (i + 1 == len(out) or not _is_number(out[i + 1])):
            out[i] = f"--clock={DEFAULT_CLOCK_RATE:g}"
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_options(argv: list[str]) -> argparse.Namespace:
    """The command line (ROS arguments removed, the program name first), checked."""
    parser = argparse.ArgumentParser(prog="hdb_replay", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    parser.add_argument("--topics", nargs="+", help="topics to play (default: all)")
    parser.add_argument("--loop", action="store_true", help="play again and again")
    parser.add_argument("--restamp", action="store_true", help="move header stamps to the playback time")
    parser.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=DEFAULT_CLOCK_RATE,
        metavar="HZ",
        help=f"publish the bag's time on /clock at HZ (default {DEFAULT_CLOCK_RATE:g}), for use_sim_time",
    )
    parser.add_argument("--wait", type=float, default=10.0, help="seconds to wait for subscribers")
    parser.add_argument("--subscribers", type=int, default=1, help="subscribers to wait for on each topic")
    options = parser.parse_args(clock_rate_given(tool_arguments(parser, argv)))
    if not 0 < options.rate < float("inf"):  # inf played every pass at once: with --loop, at full CPU
        parser.error(f"--rate must be a positive, finite speed factor, got {options.rate:g}")
    if options.subscribers < 0:
        parser.error(f"--subscribers must be 0 or more, got {options.subscribers}")
    if not 0 <= options.wait < float("inf"):  # NaN and inf waited for subscribers, silently, for good
        parser.error(f"--wait must be a finite number of seconds >= 0, got {options.wait:g}")
    if options.clock is not None and not 0 < options.clock < float("inf"):
        parser.error("--clock must be a positive rate in Hz")
    if options.clock is not None and options.restamp:
        parser.error("--clock and --restamp exclude each other: on the bag's clock the stamps stay as recorded")
    return options


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    options = parse_options(argv)
    # Not rclpy's handlers: its SIGTERM one shut the context down under a publish (a traceback, exit
    # 1, every time), its SIGINT one raised KeyboardInterrupt wherever the main thread was.
    if not init(argv, "hdb_replay", SignalHandlerOptions.NO):
        return 1
    with stop_on_signals() as requested:
        node = None
        try:
            node = ReplayNode(options.bag, options.topics, clock=options.clock is not None, loop=options.loop)
            node.wait_for_subscribers(options.subscribers, options.wait, requested.is_set)
            while not requested.is_set():
                count = node.play(options.rate, options.restamp, options.clock, requested.is_set)
                node.get_logger().info(f"played {count} messages from {options.bag}")
                if not options.loop:
                    break
            if not requested.is_set():
                node.drain()
        except (BagError, ParameterException) as error:  # ParameterException: -p use_sim_time:=[]
            rclpy.logging.get_logger("hdb_replay").fatal(parameter_refusal(error))
            return 1
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
