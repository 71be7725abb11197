"""hdb_record OUT --topics ...: records topics to an MCAP bag that ``ros2 bag play`` can play.

A topic is subscribed when its first publisher appears, with the QoS its publishers offer
(reliable / transient local only if all are), and the offered profiles go into the bag
(metadata version 9). Messages are stored as received (serialised CDR), stamped with the
receive time; under ``use_sim_time`` what arrives before the first ``/clock`` is not recorded
(``RecordNode.on_message``), and the first ``/clock`` is said when it comes. What was recorded (and
not) so far is said when it changed, every few seconds at most (``RecordNode.say_progress``). Stops
after ``--duration`` seconds or on Ctrl-C / SIGTERM, closing the bag: as every node, between two
callbacks (``common.spin``), never in the middle of writing a message.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.validate_topic_name import validate_topic_name

from hdb_collab.bags import BagError, BagWriter, Topic
from hdb_collab.nodes.common import THROTTLE, now_ns, spin, tool_arguments
from hdb_collab.nodes.qos_convert import adapted_profile, recorded_offer
from hdb_collab.nodes.replay import message_class


class RecordNode(Node):
    def __init__(self, out: Path, topics: list[str], duration: float | None) -> None:
        super().__init__("hdb_record")
        self.wanted = [self.resolve_topic_name(t) for t in topics]  # before the bag: a bad name leaves none
        self.writer = BagWriter(out)
        self.subscriptions_ = {}
        self.count = 0
        self.heard: set[str] = set()  # topics with a message recorded
        self.early: set[str] = set()  # topics with a message dropped as before the first /clock
        self.dropped = 0  # messages that came before the first /clock, not recorded
        self.clock_started = False  # under use_sim_time: the first /clock came (and was said)
        self.said, self.said_at = (0, 0), -THROTTLE  # the counts last said (recorded, dropped), and when
        self.deadline = None if duration is None else time.monotonic() + duration
        # On the steady clock, as --duration is: on the node's, under use_sim_time with no /clock, it
        # never fired, so no topic was subscribed and --duration never ended the recording.
        self.create_timer(0.05, self.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.subscribe()  # not discover(): a deadline raised here, before spin, left the bag unclosed

    def discover(self) -> None:
        """Subscribe to every wanted topic that now has publishers; stop at the deadline."""
        if self.deadline is not None and time.monotonic() >= self.deadline:
            raise SystemExit(0)
        self.say_progress()
        self.subscribe()

    def say_progress(self) -> None:
        """Say when the first /clock came (under use_sim_time recording starts then), and the counts when
        they changed, at most every ``THROTTLE`` s: before, nothing said what was recorded until the
        closing line, and the throttled warning's count of messages not recorded was the first one's."""
        if not self.clock_started and self.get_clock().ros_time_is_active and (now := now_ns(self)) > 0:
            self.clock_started = True
            self.get_logger().info(f"the first /clock came ({now / 1e9:.3f} s): recording on it")
        counts = (self.count, self.dropped)
        if counts != self.said and time.monotonic() >= self.said_at + THROTTLE:
            self.said, self.said_at = counts, time.monotonic()
            self.get_logger().info(f"recorded {self.count} messages so far{self.not_recorded()}")

    def subscribe(self) -> None:
        """Subscribe to every wanted topic that now has publishers."""
        for name in self.wanted:
            if name in self.subscriptions_:
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            msgtype = infos[0].topic_type
            offers = [recorded_offer(info.qos_profile) for info in infos]
            try:
                self.writer.add_topic(Topic(name, msgtype, tuple(offers)))
                cls = message_class(msgtype)
            except (BagError, ImportError, AttributeError, ValueError) as error:
                self.get_logger().error(f"not recording {name}: {error}", throttle_duration_sec=THROTTLE)
                continue
            qos = adapted_profile(offers, depth=500)  # deeper than ros2 bag: a busy recorder loses nothing
            self.subscriptions_[name] = self.create_subscription(
                cls, name, lambda data, topic=name: self.on_message(topic, data), qos, raw=True
            )
            self.get_logger().info(f"recording {name} ({msgtype})")

    def on_message(self, topic: str, data: bytes) -> None:
        """Write one message, stamped now; under sim time with no /clock yet it is dropped and counted.

        Stamped 0, it put 1.7e9 s of silence before the next message of a replay. Not waited for: the
        clock is set by a /clock subscription this callback would hold up (one executor).
        """
        stamp = now_ns(self)
        if stamp == 0 and self.get_clock().ros_time_is_active:
            self.dropped += 1
            self.early.add(topic)
            self.get_logger().warning(
                f"{topic}: a message not recorded: use_sim_time is true and no /clock came yet ({self.dropped} so far)",
                throttle_duration_sec=THROTTLE,
            )
            return
        self.writer.write(topic, stamp, data)
        self.count += 1
        self.heard.add(topic)

    def subscribed(self) -> list[str]:
        return list(self.subscriptions_)

    def destroy_node(self) -> None:
        self.writer.close()
        self.get_logger().info(
            f"wrote {self.count} messages on {self.subscribed()} to {self.writer.path}{self.not_recorded()}"
        )
        if unheard := self.unheard():  # an INFO line alone said so, of a bag holding nothing
            self.get_logger().warning(f"nothing recorded on {', '.join(unheard)}")
        super().destroy_node()

    def not_recorded(self) -> str:
        """What came before the first /clock and was not recorded, for a line of counts ("" for nothing)."""
        return f" ({self.dropped} before the first /clock not recorded)" if self.dropped else ""

    def unheard(self) -> list[str]:
        """Each wanted topic without a message recorded, and why."""

        def why(name: str) -> str:
            if name not in self.subscriptions_:
                return "no publisher appeared"
            return "only messages before the first /clock came" if name in self.early else "subscribed, no message came"

        return [f"{name} ({why(name)})" for name in dict.fromkeys(self.wanted) if name not in self.heard]


def parse_options(argv: list[str]) -> argparse.Namespace:
    """The command line (ROS arguments removed, the program name first), checked before any bag is made."""
    parser = argparse.ArgumentParser(prog="hdb_record", description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="bag folder to create")
    parser.add_argument("--topics", nargs="+", required=True)
    parser.add_argument("--duration", type=float, help="seconds to record (default: until stopped)")
    options = parser.parse_args(tool_arguments(parser, argv))
    if options.duration is not None and not options.duration > 0:
        parser.error(f"--duration must be a positive number of seconds, got {options.duration}")
    for topic in options.topics:  # rclpy's own check raised a traceback from inside the node
        try:
            validate_topic_name(topic)
        except InvalidTopicNameException as error:
            parser.error(f"--topics {topic!r}: {str(error).splitlines()[0].rstrip(':')}")
    return options


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    options = parse_options(argv)
    # rclpy's own Ctrl-C handler raised KeyboardInterrupt wherever the main thread was: inside the
    # bag writer it left a bag whose index or counts did not match its messages.
    return spin(lambda: RecordNode(options.out, options.topics, options.duration), args, "hdb_record")


if __name__ == "__main__":
    sys.exit(main())
