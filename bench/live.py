"""Benchmark of the live pipeline: human poses at 100 Hz, 500 Hz and 1 kHz through recogniser and synthesiser.

hdb_recogniser, hdb_synthesiser and hdb_sim_robot (for joint_states) run as processes on a ROS
domain of their own; this process publishes the GShape:JShape left-out human demonstration as
poses (repeated after a pause, stamped with the send time) for 20 s per rate and receives
``hdb/robot_path`` and ``joint_trajectory``. Latency is receive time minus the pose's stamp (one clock). An update is
dropped when a pose that moved the window on (``expected_updates``) got no trajectory. CPU is the
share of one core over the run (from /proc), memory the resident set at its end and its peak. The
nodes' own counts per rate (recogniser: poses received, window updates, paths published,
superseded by a newer pose, withheld, holds; synthesiser: paths received, trajectories published)
are read from their ``/diagnostics``, one status a second, and say where every missing answer was
lost (``lost``: poses on the way in, updates not made, paths not sent, paths not answered,
trajectories on the way out); so are their queue wait, compute time and time in the node over
their last 1000 answers (``in_node_ms``). In process, before the runs: the
time to turn a trajectory message's bytes into arrays through rclpy's message objects and with
``decode_joint_trajectory`` (what the synthesiser and the sim robot do with every message).
``--realtime-priority N`` runs every process of the pipeline, this one too, under ``SCHED_FIFO``
and ``--cpu-dma-latency US`` keeps the CPUs able to wake within US microseconds while the nodes
run (the nodes' ``realtime_priority`` and ``cpu_dma_latency`` parameters), as a robot cell runs
its control path. Writes ``bench/results/live.json`` (``make bench-live`` also
``live_realtime.json``, at priority 20 and 0 us).
Not a test: the figures depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from output import RESULTS, machine, write_json
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from hdb_collab.bags import bag_folders, demonstrations_from_bags, read_demonstration
from hdb_collab.core import HierarchicalDatabase, RecognitionConfig
from hdb_collab.core.stream import MAX_POSE_GAP
from hdb_collab.live.conversions import NS, decode_joint_trajectory, encode_joint_trajectory, joint_trajectory_arrays
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from hdb_collab.live.recognition import expected_updates
from hdb_collab.live.scheduling import check_cpu_latency, check_priority, use_realtime_priority
from hdb_collab.nodes.probe import GraphProbe

NODES = ("hdb_recogniser", "hdb_synthesiser", "hdb_sim_robot")
TICKS = os.sysconf("SC_CLK_TCK")
NODE_COUNTS = {
    "hdb_recogniser": (
        "poses_received",
        "window_updates",
        "paths_published",
        "superseded_newest_wins",
        "withheld_low_confidence",
        "holds_sent",
        "prediction_failures",
    ),
    "hdb_synthesiser": ("paths_received", "trajectories_published", "superseded_newest_wins", "refused_unsafe"),
}
REPEAT_PAUSE = 2 * MAX_POSE_GAP  # seconds between repetitions of the movement (restarts the recogniser's window)


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime, stime


def memory_mb(pid: int) -> tuple[float, float]:
    """Resident set now and its peak, in MiB."""
    status = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
    return int(status["VmRSS"].split()[0]) / 1024, int(status["VmHWM"].split()[0]) / 1024


class Driver:
    """Publishes poses and timestamps what comes back, on its own context and executor thread."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("hdb_bench_driver", context=self.context)
        self.publisher = self.node.create_publisher(
            PoseStamped, "/human/pose", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        )
        self.received: dict[str, list[tuple[int, int]]] = {"/hdb/robot_path": [], "/joint_trajectory": []}
        for topic in self.received:
            self.node.create_subscription(
                JointTrajectory, topic, lambda data, t=topic: self.on_message(t, data), 100, raw=True
            )
        self.status: dict[str, dict[str, str]] = {"hdb_recogniser": {}, "hdb_synthesiser": {}}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def on_message(self, topic: str, data: bytes) -> None:
        now = self.node.get_clock().now().nanoseconds
        stamp = int.from_bytes(data[4:8], "little", signed=True) * NS + int.from_bytes(data[8:12], "little")
        self.received[topic].append((stamp, now))

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name in self.status:
                self.status[status.name] = {kv.key: kv.value for kv in status.values}

    def stage_ms(self) -> dict[str, dict[str, float]]:
        """Each node's queue wait, compute and time in the node (ms: median, p99, max) over its
        recent answers (``hdb_collab.live.latency``), from its newest status."""
        return {
            node: {key: float(value) for key, value in status.items() if "_ms_" in key}
            for node, status in self.status.items()
        }

    def counts(self) -> dict[str, dict[str, int]]:
        """The nodes' own running counts, from their newest ``/diagnostics`` status."""
        return {node: {key: int(self.status[node].get(key, -1)) for key in keys} for node, keys in NODE_COUNTS.items()}

    def stream(self, positions: np.ndarray, period: float, rate: float, seconds: float) -> np.ndarray:
        """Send ``positions`` (sampled every ``period``) at ``rate`` Hz; returns the stamps sent.

        The movement repeats with a pause of ``REPEAT_PAUSE`` seconds in between, as a person
        doing the task again: the pause restarts the recogniser's window (longer than its
        ``max_pose_gap``), where a loop without one would jump from the end to the start.
        """
        duration = (len(positions) - 1) * period
        cycle = duration + REPEAT_PAUSE
        grid = np.arange(len(positions)) * period
        moments = np.arange(int(seconds * rate)) / rate
        moments = moments[moments % cycle <= duration]
        stamps = np.empty(moments.size, dtype=np.int64)
        start = time.monotonic()
        msg = PoseStamped()
        msg.header.frame_id = "world"
        for k, moment in enumerate(moments):
            delay = start + moment - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            t = moment % cycle
            msg.pose.position.x = float(np.interp(t, grid, positions[:, 0]))
            msg.pose.position.y = float(np.interp(t, grid, positions[:, 1]))
            now = self.node.get_clock().now()
            msg.header.stamp = now.to_msg()
            stamps[k] = now.nanoseconds
            self.publisher.publish(msg)
        return stamps

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def latency_ms(pairs: list[tuple[int, int]], sent: set[int]) -> dict[str, float]:
    values = np.array([(now - stamp) / 1e6 for stamp, now in pairs if stamp in sent])
    if values.size == 0:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "median": float(np.median(values)),
        "p99": float(np.percentile(values, 99)),
        "max": float(values.max()),
    }


def decoding_ms(points: int, repeats: int = 200) -> dict[str, float]:
    """Median ms to turn a trajectory's CDR bytes into arrays: rclpy's message objects, and numpy."""
    times = np.arange(points) * 0.05
    positions = np.random.default_rng(0).normal(size=(points, 2))
    data = encode_joint_trajectory(0, "", ["joint_1", "joint_2"], times, positions, positions)
    ways = {
        "rclpy_message_ms": lambda: joint_trajectory_arrays(deserialize_message(data, JointTrajectory)),
        "numpy_raw_ms": lambda: decode_joint_trajectory(data),
    }
    medians = {}
    for name, way in ways.items():
        spent = []
        for _ in range(repeats):
            began = time.perf_counter()
            way()
            spent.append(time.perf_counter() - began)
        medians[name] = float(np.median(spent) * 1e3)
    return medians


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bags", type=Path, default=Path(__file__).parents[1] / "bags" / "GShape_JShape")
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 500.0, 1000.0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--out", type=Path, default=RESULTS / "live.json")
    parser.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        help="SCHED_FIFO priority of every process of the pipeline, this driver's too (0: normal scheduling)",
    )
    parser.add_argument(
        "--cpu-dma-latency",
        type=int,
        default=-1,
        help="the nodes keep every CPU able to wake within this many microseconds (-1: the system's setting)",
    )
    args = parser.parse_args(argv)
    check_priority(args.realtime_priority)
    check_cpu_latency(args.cpu_dma_latency)

    bags = bag_folders([args.bags])
    demos, _ = demonstrations_from_bags(bags[:6])
    db = HierarchicalDatabase().fit(demos)
    truth = read_demonstration(bags[6])
    window = RecognitionConfig().window
    results: dict = {
        "machine": machine(),
        "realtime_priority": args.realtime_priority,
        "cpu_dma_latency": args.cpu_dma_latency,
        "model": {"bags": str(args.bags), "period_ms": db.t_D * 1e3, "levels": db.depth},
        "runs": [],
        # What the synthesiser (a path) and the sim robot (a trajectory) do with every message.
        "trajectory_decoding": {f"{points}_points": decoding_ms(points) for points in (100, 1000)},
    }
    print(f"trajectory decoding: {results['trajectory_decoding']}")
    with tempfile.TemporaryDirectory() as tmp, ros_domain() as domain, ProcessGroup(domain, Path(tmp)) as group:
        model = db.save(Path(tmp) / "model.hdb")
        start = ", ".join(repr(float(p)) for p in truth.robot[0])
        realtime = (
            "-p",
            f"realtime_priority:={args.realtime_priority}",
            "-p",
            f"cpu_dma_latency:={args.cpu_dma_latency}",
        )
        group.start("hdb_recogniser", node_command("recogniser", "--ros-args", "-p", f"model_path:={model}", *realtime))
        group.start("hdb_synthesiser", node_command("synthesiser", "--ros-args", *realtime))
        group.start(
            "hdb_sim_robot", node_command("sim_robot", "--ros-args", "-p", f"initial_positions:=[{start}]", *realtime)
        )
        driver = Driver(domain)
        refused = use_realtime_priority(args.realtime_priority).problems  # the driver's threads, its executor's too
        if refused:
            print(f"realtime priority refused for the driver: {refused[0]}")
        try:
            with GraphProbe(domain) as probe:
                probe.wait_for_subscribers("/human/pose", 1)
                probe.wait_for_subscribers("/hdb/robot_path", 2)
                probe.wait_for_subscribers("/joint_trajectory", 2)
                probe.wait_for_subscribers("/joint_states", 2)
            waited = time.monotonic() + 10.0
            while not all(driver.status.values()) and time.monotonic() < waited:
                time.sleep(0.1)  # the nodes' first counts, to take the runs' counts from
            pids = {name: group.children[name].pid for name in NODES}
            for rate in args.rates:
                for values in driver.received.values():
                    values.clear()
                cpu_before = {name: cpu_seconds(pid) for name, pid in pids.items()}
                counts_before = driver.counts()
                began = time.monotonic()
                stamps = driver.stream(truth.human, db.t_D, rate, args.seconds)
                time.sleep(2.5)  # answers in flight and a diagnostics status arrive; the gap restarts the stream
                elapsed = time.monotonic() - began
                updates = stamps[expected_updates(stamps, db.t_D, window)]
                sent = set(updates.tolist())
                paths = {s for s, _ in driver.received["/hdb/robot_path"]}
                trajectories = {s for s, _ in driver.received["/joint_trajectory"]}
                run = {
                    "rate_hz": rate,
                    "seconds": args.seconds,
                    "poses_sent": int(stamps.size),
                    "window_updates": int(updates.size),
                    "paths_received": len(paths & sent),
                    "trajectories_received": len(trajectories & sent),
                    "updates_dropped": int(len(sent - trajectories)),
                    "paths_dropped": int(len(sent - paths)),
                    "latency_ms": {
                        "pose_to_trajectory": latency_ms(driver.received["/joint_trajectory"], sent),
                        "pose_to_path": latency_ms(driver.received["/hdb/robot_path"], sent),
                    },
                    "nodes": {},
                    "node_counts": {
                        node: {key: value - counts_before[node][key] for key, value in counts.items()}
                        for node, counts in driver.counts().items()
                    },
                }
                run["in_node_ms"] = driver.stage_ms()
                recogniser, synthesiser = (run["node_counts"][n] for n in ("hdb_recogniser", "hdb_synthesiser"))
                # Where the missing answers were lost: poses on the way in (best effort), window
                # updates the recogniser did not make of the poses it got, paths it did not send
                # (superseded, withheld), paths the synthesiser did not answer, trajectories that
                # did not reach this process.
                run["lost"] = {
                    "poses_in_transport": run["poses_sent"] - recogniser["poses_received"],
                    "updates_not_made": run["window_updates"] - recogniser["window_updates"],
                    "paths_not_sent": recogniser["window_updates"] - recogniser["paths_published"],
                    "paths_not_answered": recogniser["paths_published"]
                    + recogniser["holds_sent"]
                    - synthesiser["trajectories_published"],
                    "trajectories_in_transport": synthesiser["trajectories_published"]
                    - len(driver.received["/joint_trajectory"]),
                }
                for name, pid in pids.items():
                    rss, peak = memory_mb(pid)
                    run["nodes"][name] = {
                        "cpu_percent_of_one_core": 100 * (cpu_seconds(pid) - cpu_before[name]) / elapsed,
                        "rss_mb": rss,
                        "peak_rss_mb": peak,
                    }
                results["runs"].append(run)
                trajectory = run["latency_ms"]["pose_to_trajectory"]
                print(
                    f"{rate:5.0f} Hz: {run['window_updates']} updates, {run['updates_dropped']} dropped, "
                    f"pose-to-trajectory median {trajectory['median']:.1f} ms, p99 {trajectory['p99']:.1f} ms, "
                    f"max {trajectory['max']:.1f} ms; lost: "
                    + ", ".join(f"{k} {v}" for k, v in run["lost"].items())
                    + "; CPU "
                    + ", ".join(f"{n} {v['cpu_percent_of_one_core']:.0f} %" for n, v in run["nodes"].items())
                )
                for node, stages in run["in_node_ms"].items():
                    print(
                        f"        {node}: "
                        + ", ".join(
                            f"{stage} {stages.get(f'{stage}_ms_median', float('nan')):.2f} / "
                            f"{stages.get(f'{stage}_ms_p99', float('nan')):.2f} ms"
                            for stage in ("queue_wait", "compute", "in_node")
                        )
                        + " (median / p99)"
                    )
        finally:
            driver.close()
    results["machine"]["load_after"] = os.getloadavg()
    write_json(args.out, results)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
