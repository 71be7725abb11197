"""The nodes' compute per answer in process, to set beside what they report live (``bench-live``).

A recogniser and a synthesiser are made in this process (worker threads not started, nothing
spun, publishers replaced by lists) on the GShape:JShape model; the left-out demonstration is
fed pose by pose to the recogniser (``process_batch`` and ``on_batch``, one pose a batch, as the
live node does when it keeps up), and the paths it gave to the synthesiser (``synthesise``:
decode, DMP, limits, encode). Each is done twice: back to back, then paced, sleeping one database
period before each input as a live node waits for its next one (its caches go cold meanwhile).
Writes ``bench/results/node_compute.json``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import rclpy
from output import RESULTS, machine, timing_ms, write_json
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hdb_collab.bags import bag_folders, demonstrations_from_bags, read_demonstration
from hdb_collab.core import HierarchicalDatabase
from hdb_collab.live.conversions import NS
from hdb_collab.live.worker import Sample, process_batch
from hdb_collab.nodes.recogniser import RecogniserNode
from hdb_collab.nodes.synthesiser import SynthesiserNode


def stamped_now(data: bytes) -> bytes:
    """A serialised ``JointTrajectory`` (little-endian CDR) with its header stamped now."""
    now = time.time_ns()
    return data[:4] + (now // NS).to_bytes(4, "little", signed=True) + (now % NS).to_bytes(4, "little") + data[12:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bags", type=Path, default=Path(__file__).parents[1] / "bags" / "GShape_JShape")
    parser.add_argument("--out", type=Path, default=RESULTS / "node_compute.json")
    args = parser.parse_args(argv)
    bags = bag_folders([args.bags])
    demos, _ = demonstrations_from_bags(bags[:6])
    truth = read_demonstration(bags[6])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=0)  # nothing is spun: no message goes on the wire
    with tempfile.TemporaryDirectory() as tmp:
        model = HierarchicalDatabase().fit(demos).save(Path(tmp) / "model.hdb")
        recogniser = RecogniserNode(
            start_worker=False, context=context, parameter_overrides=[Parameter("model_path", value=str(model))]
        )
    synthesiser = SynthesiserNode(start_worker=False, context=context)
    paths: list[bytes] = []
    recogniser.path_pub.publish = paths.append
    recogniser.human_pub.publish = lambda message: None
    synthesiser.publisher.publish = lambda message: None
    state = JointState(name=list(recogniser.live.model.joint_names))
    pacings = ("back_to_back", "paced")
    batch_seconds: dict[str, list[float]] = {pacing: [] for pacing in pacings}
    send_seconds: dict[str, list[float]] = {pacing: [] for pacing in pacings}
    synthesis_seconds: dict[str, list[float]] = {pacing: [] for pacing in pacings}
    period = recogniser.live.model.period
    try:
        start = time.time_ns()
        for pass_number, pacing in enumerate(pacings):
            first = len(truth.human) + 10  # the second pass after a gap that restarts the window
            for k, position in enumerate(truth.human):
                if pacing == "paced":
                    time.sleep(period)
                stamp = start + int((pass_number * first + k) * period * NS)
                state.position, state.velocity = [float(v) for v in truth.robot[k]], [0.0] * truth.robot.shape[1]
                recogniser.joint_state = (state, time.time_ns())
                began = time.perf_counter()
                sample = Sample(stamp, position, "world", time.monotonic_ns())
                batch = process_batch(recogniser.live, [sample], recogniser.robot_state)
                batch_seconds[pacing].append(time.perf_counter() - began)
                began = time.perf_counter()
                recogniser.on_batch(batch)
                send_seconds[pacing].append(time.perf_counter() - began)
        paths = paths[: len(paths) // 2]  # the first pass's
        for pacing, seconds in synthesis_seconds.items():
            for data in paths:
                if pacing == "paced":
                    time.sleep(period)
                synthesiser.on_joint_state(state)  # fresh, stamped 0: judged by its arrival
                data = stamped_now(data)  # as a path arrives live, not the seconds-old one recorded
                began = time.perf_counter()
                synthesiser.synthesise(data)
                seconds.append(time.perf_counter() - began)
    finally:
        recogniser.destroy_node()
        synthesiser.destroy_node()
        rclpy.try_shutdown(context=context)
    if synthesiser.published != 2 * len(paths):
        raise SystemExit(f"{synthesiser.published} of {2 * len(paths)} paths synthesised: not timings of synthesis")
    results = {
        "machine": machine(),
        **{f"recogniser_process_batch_{pacing}": timing_ms(seconds) for pacing, seconds in batch_seconds.items()},
        **{f"recogniser_on_batch_{pacing}": timing_ms(seconds) for pacing, seconds in send_seconds.items()},
        **{f"synthesiser_synthesise_{pacing}": timing_ms(seconds) for pacing, seconds in synthesis_seconds.items()},
        "trajectories_published": synthesiser.published,
    }
    print(json.dumps(results, indent=2))
    write_json(args.out, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
