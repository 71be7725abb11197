"""Load: human poses at 1 kHz for 60 s through recogniser, synthesiser and sim robot (real processes).

Checked: no node dies, nothing is lost unaccounted (every window update answered or superseded by a
newer one), the recogniser's inbox stays short (it keeps up, or drops old poses by design), memory
(RSS, sampled every second) does not grow, and the pose-to-trajectory latency stays bounded. The
figures are printed in the reliability summary; ``make bench-reliability`` runs only this test and
also writes them to ``bench/results/reliability.json``. ``HDB_LOAD_SECONDS`` shortens the run for
debugging (the suite runs the full 60 s).
"""

from __future__ import annotations

import json
import math
import os
import platform
import threading
import time
from pathlib import Path

import numpy as np

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, RecognitionConfig
from hdb_collab.core.stream import HumanStream
from hdb_collab.live.accounting import recogniser_counts, synthesiser_counts, unaccounted
from hdb_collab.live.controller import check_joint_trajectory
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from hdb_collab.live.recognition import method_for
from test.nodes.conftest import gshape_training, wait_for_log
from test.reliability.driver import Driver, recogniser_idle

SECONDS = float(os.environ.get("HDB_LOAD_SECONDS", "60"))
RATE = 1000.0
NODES = ("hdb_recogniser", "hdb_synthesiser", "hdb_sim_robot")
JOINTS = ("joint_1", "joint_2")


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    array = np.array(values) * 1e3
    return {"median": float(np.median(array)), "p99": float(np.percentile(array, 99)), "max": float(array.max())}


def answers_arrived(driver: Driver, since_ns: int, synthesiser: bool = True) -> dict[str, str]:
    """Wait until the answers in flight at the stream's end (``since_ns``) have arrived: the recogniser
    idle and every path it sent here; with ``synthesiser``, that settled too (every path received, its
    counts alike in two diagnostics apart) and every trajectory it sent here. Returns the recogniser's
    diagnostics."""
    received, values = recogniser_idle(driver, since_ns)
    paths = int(values["paths_published"]) + int(values["holds_sent"])
    driver.wait_for(lambda: driver.count("/hdb/robot_path") >= paths, 30, f"the recogniser's {paths} paths")
    if synthesiser:

        def every_path(values: dict[str, str]) -> bool:
            return int(values["paths_received"]) >= paths

        keys = ("paths_received", "trajectories_published", "superseded_newest_wins")
        done = driver.wait_for_settled("hdb_synthesiser", keys, received, every_path, 30, "the synthesiser done")[1]
        sent = int(done["trajectories_published"])
        driver.wait_for(lambda: driver.count("/joint_trajectory") >= sent, 30, f"the synthesiser's {sent} trajectories")
    return values


def test_1khz_poses_for_60_seconds(gshape, tmp_path, tally):
    start = ", ".join(repr(float(p)) for p in gshape.robot[0])
    commands = {
        "hdb_recogniser": node_command("recogniser", "--ros-args", "-p", f"model_path:={gshape.model}"),
        "hdb_synthesiser": node_command("synthesiser"),
        "hdb_sim_robot": node_command("sim_robot", "--ros-args", "-p", f"initial_positions:=[{start}]"),
    }
    samples: list[dict] = []
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        for name, command in commands.items():
            group.start(name, command)
        for name in NODES:
            wait_for_log(group, name, "ready")
        driver.wait_for_subscribers(driver.pose_pub)
        driver.wait_for(lambda: driver.node.count_publishers("/joint_trajectory") >= 1, what="the synthesiser")
        driver.wait_for_pipeline()
        pids = {name: group.children[name].pid for name in NODES}
        cpu_before = {name: cpu_seconds(pid) for name, pid in pids.items()}
        # The left-out demonstration, looped, sampled at 1 kHz along its own timing.
        duration = (len(gshape.human) - 1) * gshape.period
        t = (np.arange(int(SECONDS * RATE)) / RATE) % duration
        grid = np.arange(len(gshape.human)) * gshape.period
        poses = np.stack([np.interp(t, grid, c) for c in gshape.human.T], axis=1)
        sent: list[int] = []
        streamer = threading.Thread(target=lambda: sent.extend(driver.stream(poses, 0.0, rate=RATE)), daemon=True)
        began = time.monotonic()
        streamer.start()
        while streamer.is_alive():
            elapsed = time.monotonic() - began
            samples.append({"t": round(elapsed, 2), **{name: rss_mb(pid) for name, pid in pids.items()}})
            streamer.join(timeout=max(0.0, len(samples) - elapsed))
        wall = time.monotonic() - began
        diagnostics = answers_arrived(driver, driver.now_ns())
        cpu = {name: 100 * (cpu_seconds(pid) - cpu_before[name]) / wall for name, pid in pids.items()}
        alive = {name: group.alive(name) for name in NODES}
        for name in NODES:
            group.stop(name)
        recogniser = recogniser_counts(group.log("hdb_recogniser", 40))
        synthesiser = synthesiser_counts(group.log("hdb_synthesiser", 40))
        sent_at = set(sent)
        paths = [
            (r.received_ns - r.stamp_ns) / 1e9 for r in driver.since("/hdb/robot_path", 0) if r.stamp_ns in sent_at
        ]
        trajectories = [
            (r.received_ns - r.stamp_ns) / 1e9 for r in driver.since("/joint_trajectory", 0) if r.stamp_ns in sent_at
        ]
        invalid = []
        for received in driver.since("/joint_trajectory", 0):  # what a controller would have refused
            names, times, positions, velocities = received.trajectory()
            invalid += check_joint_trajectory(names, times, positions, velocities, controller_joints=JOINTS)
    assert all(alive.values()), alive
    assert invalid == [], invalid[:5]
    rss = {name: [s[name] for s in samples] for name in NODES}
    settled = [k for k, s in enumerate(samples) if s["t"] >= 10.0] or [0]
    growth = {name: float(values[-1] - values[settled[0]]) for name, values in rss.items()}
    figures = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load": os.getloadavg()},
        "seconds": SECONDS,
        "rate_hz": RATE,
        "poses_sent": len(sent),
        "send_rate_hz": len(sent) / wall,
        "recogniser": recogniser,
        "synthesiser": synthesiser,
        "inbox_largest": int(diagnostics.get("inbox_largest", -1)),
        "inbox_overflowed": int(diagnostics.get("inbox_overflowed", -1)),
        "latency_ms": {"pose_to_path": percentiles(paths), "pose_to_trajectory": percentiles(trajectories)},
        "cpu_percent_of_one_core": cpu,
        "rss_mb": {
            name: {
                "at_10s": values[settled[0]],
                "end": values[-1],
                "max": max(values),
                "growth_10s_to_end": growth[name],
            }
            for name, values in rss.items()
        },
        "rss_samples": samples,
    }
    if out := os.environ.get("HDB_RELIABILITY_RESULTS"):
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(figures, indent=2) + "\n")
    latency = figures["latency_ms"]["pose_to_trajectory"]
    path_latency = figures["latency_ms"]["pose_to_path"]
    tally.figure(
        "load 1 kHz",
        f"{len(sent)} poses in {wall:.1f} s, {recogniser['updates']} window updates: {recogniser['published']} paths,"
        f" {recogniser['superseded']} superseded (recogniser), {synthesiser['published']} trajectories,"
        f" {synthesiser['superseded']} superseded (synthesiser); inbox at most {figures['inbox_largest']},"
        f" {figures['inbox_overflowed']} overflowed",
    )
    tally.figure(
        "load latency",
        f"pose-to-path median {path_latency['median']:.1f} ms, p99 {path_latency['p99']:.1f} ms; pose-to-trajectory"
        f" median {latency['median']:.1f} ms, p99 {latency['p99']:.1f} ms, max {latency['max']:.1f} ms",
    )
    tally.figure(
        "load RSS",
        ", ".join(
            f"{name} {v['at_10s']:.1f} -> {v['end']:.1f} MB (max {v['max']:.1f})"
            for name, v in figures["rss_mb"].items()
        ),
    )
    tally.figure("load CPU", ", ".join(f"{name} {value:.0f} %" for name, value in cpu.items()))
    tally.lost("window updates under load neither answered nor superseded", unaccounted(recogniser))
    assert len(sent) == int(SECONDS * RATE)
    assert recogniser["failed"] == 0 and synthesiser["rejected"] == 0
    assert figures["inbox_overflowed"] == 0 and figures["inbox_largest"] < RATE  # under a second of poses queued
    assert max(growth.values()) < 20.0, growth  # MB: no growth with the length of the run
    assert latency["median"] < 250.0 and latency["p99"] < 1000.0, latency  # bounded, not growing with the queue
    tally.fault("1 kHz human poses for the whole run (load)")


SLOW_SECONDS = float(os.environ.get("HDB_SLOW_SECONDS", "15"))


def fastest_update(db: HierarchicalDatabase, human: np.ndarray, config: RecognitionConfig, updates: int = 50) -> float:
    """The fastest of ``updates`` window updates of HDB's search with ``config`` (s, timed here), spread
    over the demonstration ``human`` ``(N, d)`` streamed on the model's period."""
    method = method_for(db, "hdb", config)
    stream = HumanStream(db.t_D, human.shape[1])
    states = [state for k, position in enumerate(human) for state in stream.push(k * db.t_D, position).states]
    timed = set(np.linspace(config.window - 1, len(states) - 1, updates).astype(int).tolist())
    fastest = float("inf")
    for k, state in enumerate(states):
        method.observe(state)
        if k in timed:
            began = time.perf_counter()
            method.predict(db.robot[0])
            fastest = min(fastest, time.perf_counter() - began)
    return fastest


def saturating_search(db: HierarchicalDatabase, human: np.ndarray) -> tuple[RecognitionConfig, float]:
    """The search with the shortest window at which every update of ``human`` takes longer than two
    database periods on this machine, and that fastest update (s).

    The search starts at the deepest level: every update compares each state of the window with all
    its nodes, wherever the person is, so the time grows with the window alone, and the window is
    scaled by what is still missing until it is enough. Two periods: every batch then spans two
    updates or more, and newest wins must supersede half of them or more; not much more, as every
    answer waits for the batch before it and its own."""
    window, longest = RecognitionConfig().window, min(int(np.diff(db.offsets).max()), len(human))
    while window <= longest:
        config = RecognitionConfig(window=window, start_level=db.depth)
        if (fastest := fastest_update(db, human, config)) > 2 * db.t_D:
            return config, fastest
        window = max(window + 1, math.ceil(window * 2 * db.t_D / fastest))
    raise AssertionError(f"no window of at most {longest} states makes an update take two periods")


def test_a_recogniser_slower_than_the_stream_answers_the_newest_pose(gshape, tmp_path, tally):
    """A window long enough that every update takes more than two database periods (timed in this run,
    ``saturating_search``): the recogniser falls behind a 1 kHz stream, as on a starved CPU. Newest
    wins keeps its answers fresh and supersedes the updates it cannot answer."""
    fine = DatabaseConfig(min_node_size=20, variability_threshold=0.05, max_levels=8)
    db = HierarchicalDatabase(fine).fit(gshape_training().demonstrations, human_frame="world")
    model = db.save(tmp_path / "fine.hdb")
    config, fastest = saturating_search(db, gshape.human)
    slow = ["-p", f"model_path:={model}", "-p", f"window:={config.window}", "-p", f"start_level:={config.start_level}"]
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        group.start("hdb_recogniser", node_command("recogniser", "--ros-args", *slow))
        wait_for_log(group, "hdb_recogniser", "ready")
        driver.wait_for_subscribers(driver.pose_pub)
        driver.wait_for(lambda: driver.node.count_publishers("/hdb/robot_path") >= 1, what="the recogniser")
        before = driver.now_ns()
        driver.wait_for(lambda: driver.status("hdb_recogniser", before) is not None, 10, "diagnostics")
        busy_before = float(driver.status_values("hdb_recogniser", before)["busy_seconds"])
        duration = (len(gshape.human) - 1) * gshape.period
        t = (np.arange(int(SLOW_SECONDS * RATE)) / RATE) % duration
        grid = np.arange(len(gshape.human)) * gshape.period
        began = time.monotonic()
        sent = driver.stream(np.stack([np.interp(t, grid, c) for c in gshape.human.T], axis=1), 0.0, rate=RATE)
        wall = time.monotonic() - began
        diagnostics = answers_arrived(driver, driver.now_ns(), synthesiser=False)
        assert group.alive("hdb_recogniser")
        group.stop("hdb_recogniser")
        counts = recogniser_counts(group.log("hdb_recogniser", 40))
        sent_at = set(sent)
        ages = [(r.received_ns - r.stamp_ns) / 1e9 for r in driver.since("/hdb/robot_path", 0) if r.stamp_ns in sent_at]
    # Timed again, the faster kept: a load on the machine as it was first timed made it look slower
    # than the recogniser may have been, and the bound below too tight.
    fastest = min(fastest, fastest_update(db, gshape.human, config))
    latency = percentiles(ages)
    busy = (float(diagnostics["busy_seconds"]) - busy_before) / wall
    # The one recognition thread answers one update a batch, and each answer's search took at least
    # ``fastest``; none before the window was first full, window - 1 periods into the stream. So
    # while the poses came it could answer at most this many, and two more once they stopped (the
    # batch under way, and the one taking what queued meanwhile). The rest of the updates it must
    # have superseded, not queued (a queue answers them all, late).
    answerable = (wall - (config.window - 1) * db.t_D) / fastest + 2
    tally.figure(
        "slow recogniser at 1 kHz",
        f"window {config.window}, updates of {fastest * 1e3:.1f} ms or more ({db.t_D * 1e3:.1f} ms apart);"
        f" busy {busy:.0%} of the run; {counts['updates']} window updates: {counts['published']} paths,"
        f" {counts['superseded']} superseded (at most {answerable:.0f} answerable);"
        f" inbox at most {diagnostics.get('inbox_largest')}; pose-to-path median {latency['median']:.1f} ms,"
        f" p99 {latency['p99']:.1f} ms, max {latency['max']:.1f} ms",
    )
    lost = unaccounted(counts)
    tally.lost("window updates of a recogniser slower than the stream, unaccounted", lost)
    assert counts["updates"] > answerable, (counts, answerable)  # saturated, as the window was chosen to
    assert counts["superseded"] >= counts["updates"] - answerable, (counts, answerable)
    assert latency["p99"] < 1000.0, latency  # its answers stay fresh: no queue builds up
    assert int(diagnostics["inbox_overflowed"]) == 0
    tally.fault("recogniser slower than a 1 kHz stream (newest wins)")
