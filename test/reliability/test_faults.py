"""Faults with real processes: the builder killed while writing, nodes killed and restarted while poses stream,
models announced while the recogniser is busy.
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hdb_collab.bags import bag_folders, demonstrations_from_bags
from hdb_collab.core import DatabaseConfig, HierarchicalDatabase
from hdb_collab.core.model_file import file_sha256
from hdb_collab.core.stop_signals import stop_on_signals
from hdb_collab.live.accounting import recogniser_counts, unaccounted
from hdb_collab.live.controller import check_joint_trajectory
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from test.nodes.conftest import robot_means, source_of, until, wait_for_log
from test.reliability.conftest import BAGS, log_time
from test.reliability.driver import Driver

IN_CREATE = 0x100


class CreationWatch:
    """inotify on a folder: calls ``on_create(name)`` the moment a file is created in it (Linux)."""

    def __init__(self, folder: Path) -> None:
        self.libc = ctypes.CDLL("libc.so.6", use_errno=True)
        self.fd = self.libc.inotify_init1(os.O_NONBLOCK)
        if self.fd < 0 or self.libc.inotify_add_watch(self.fd, str(folder).encode(), IN_CREATE) < 0:
            pytest.skip(f"inotify unavailable (errno {ctypes.get_errno()})")

    def wait(self, timeout: float) -> list[str]:
        """Names created within ``timeout`` seconds (empty if none)."""
        ready, _, _ = select.select([self.fd], [], [], timeout)
        if not ready:
            return []
        data = os.read(self.fd, 65536)
        names, offset = [], 0
        while offset < len(data):
            _, _, _, length = np.frombuffer(data[offset : offset + 16], dtype=np.uint32)[:4]
            raw = data[offset + 16 : offset + 16 + int(length)]
            names.append(raw.split(b"\0", 1)[0].decode())
            offset += 16 + int(length)
        return names

    def close(self) -> None:
        os.close(self.fd)


def is_temporary(name: str, target: Path) -> bool:
    """Whether ``name`` is that of a temporary file ``write_atomically`` makes beside ``target``."""
    return name.startswith(f".{target.name}.") and name.endswith(".tmp")


def all_stopped(pid: int) -> bool:
    """Every thread of process ``pid`` is stopped: SIGSTOP takes effect in each as it next enters the
    kernel, not yet when ``kill`` returns (Linux)."""
    states = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            states.append((task / "stat").read_text().rsplit(")", 1)[1].split()[0])
        except OSError:  # a thread that ended meanwhile
            continue
    return all(state == "T" for state in states)


def build_command(output: Path) -> list[str]:
    bags = [str(b) for b in bag_folders([BAGS / "GShape_JShape", BAGS / "Trapezoid_Worm"])]
    return node_command(
        "builder",
        "--ros-args",
        "-p",
        f"demonstrations:=[{', '.join(bags)}]",
        "-p",
        f"output:={output}",
        "-p",
        "announce_timeout:=0.1",
        "-p",
        "max_levels:=6",
        "-p",
        "kmeans_restarts:=1",
    )


def test_the_builder_killed_while_writing_leaves_the_previous_model_intact(group, tmp_path, tally):
    out = tmp_path / "model.hdb"
    demos, _ = demonstrations_from_bags(bag_folders([BAGS / "GShape_JShape"])[:2])
    HierarchicalDatabase(DatabaseConfig(max_levels=4, kmeans_restarts=1)).fit(demos).save(out)
    before, sha = out.read_bytes(), file_sha256(out)
    # Killed while building (before any byte of the new model is written).
    group.start("hdb_builder", build_command(out))
    wait_for_log(group, "hdb_builder", "demonstrations, .* samples")
    group.children["hdb_builder"].send_signal(signal.SIGKILL)
    group.children["hdb_builder"].wait(30)
    assert out.read_bytes() == before
    HierarchicalDatabase.load(out)
    tally.fault("builder SIGKILL while building")
    # Killed while writing: stopped (SIGSTOP) the moment its temporary file appears. Still writing if
    # that file is there once every thread has stopped (the rename over the model takes its name
    # away): then SIGKILLed, and the previous model must be intact, so a writer over the model in
    # place fails here.
    hits = 0
    for _attempt in range(6):
        watch = CreationWatch(tmp_path)
        try:
            child = group.start("hdb_builder", build_command(out))
            created: list[str] = []  # this build's temporary file (a killed one's stays behind)
            deadline = time.monotonic() + 180
            while time.monotonic() < deadline and child.poll() is None:
                if created := [n for n in watch.wait(0.5) if is_temporary(n, out)]:
                    child.send_signal(signal.SIGSTOP)
                    break
        finally:
            watch.close()
        if created:
            # Done and gone before the signal came, the builder is no longer writing either.
            done = until(lambda c=child: all_stopped(c.pid) or c.poll() is not None, 10)
            assert done, f"the builder {child.pid} did not stop"
            writing = (tmp_path / created[0]).exists()
            child.send_signal(signal.SIGKILL)
            child.wait(30)
            if writing:
                hits += 1
                tally.lost("previous model after the builder was killed while writing", int(out.read_bytes() != before))
                HierarchicalDatabase.load(out)
                tally.fault("builder SIGKILL while writing the model")
                if hits >= 2:
                    break
                continue
        child.wait(60)
        # Too late (the rename had happened): that build is complete; start again from the previous model.
        out.write_bytes(before)
    assert hits >= 1, "no attempt stopped the builder while it was writing"
    leftovers = [p for p in tmp_path.iterdir() if is_temporary(p.name, out)]
    tally.figure("builder kills while writing", f"{hits}, temporary files left behind: {len(leftovers)}")
    # The next build runs normally and replaces the model.
    group.run("hdb_builder", build_command(out), 300)
    assert file_sha256(out) != sha and HierarchicalDatabase.load(out).n_demos == 14


def test_the_builder_stopped_by_sigterm_while_it_announces_exits_cleanly(group, tmp_path):
    """rclpy's SIGTERM handler shut the context down under the builder's wait for a subscriber: the
    model was written, and the builder exited 1 with a traceback ("publisher's context is invalid")."""
    out = tmp_path / "model.hdb"
    child = group.start("hdb_builder", [*build_command(out), "-p", "announce_timeout:=60.0"])
    wait_for_log(group, "hdb_builder", "built .* levels")  # written; waiting for an hdb/model subscriber
    child.send_signal(signal.SIGTERM)
    assert child.wait(10) == 0, group.log("hdb_builder")
    assert "Traceback" not in group.log("hdb_builder"), group.log("hdb_builder")
    assert HierarchicalDatabase.load(out).n_demos == 14


# A build whose tree takes some 10 s to grow (1400 leaves), so a signal sent once the bags are read
# lands in it with a wide margin.
SLOW_TREE = ["-p", "min_node_size:=10", "-p", "variability_threshold:=0.0", "-p", "max_levels:=12"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_the_builder_stopped_during_the_build_exits_non_zero_and_leaves_the_previous_model(group, tmp_path, tally, sig):
    """SIGINT during the build exited 0 without a word, having written nothing; SIGTERM let the build
    finish, replace the model and exit 0. A batch job that wrote nothing must say so and fail: one
    line, no traceback, exit 128 + the signal's number, the previous model untouched."""
    out = tmp_path / "model.hdb"
    demos, _ = demonstrations_from_bags(bag_folders([BAGS / "GShape_JShape"])[:2])
    HierarchicalDatabase(DatabaseConfig(max_levels=4, kmeans_restarts=1)).fit(demos).save(out)
    before, stat = out.read_bytes(), out.stat()
    child = group.start("hdb_builder", [*build_command(out), *SLOW_TREE])
    wait_for_log(group, "hdb_builder", "demonstrations, .* samples")  # the bags read, the tree growing
    child.send_signal(sig)
    code = child.wait(120)  # a guard against a hang only
    log = group.log("hdb_builder")
    assert code == 128 + sig and "Traceback" not in log, log
    name = signal.Signals(sig).name
    assert log.splitlines()[-1].endswith(
        f"build interrupted by {name}: no model written; the previous model {out} is left as it was"
    ), log
    assert "built" not in log, log
    assert out.read_bytes() == before and (out.stat().st_ino, out.stat().st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".model.hdb.")]
    tally.fault(f"builder {name} during the build (exit {code}, previous model kept)")


# --- nodes killed and restarted while poses stream -------------------------------------------

LIMITS = ["-p", "limit_joint_names:=['*']", "-p", "max_velocity:=[200.0]"]


class Streamer:
    """Streams the left-out demonstration's poses, looped, from a thread (stamped with the send time)."""

    def __init__(self, driver: Driver, human: np.ndarray, period: float) -> None:
        self.driver, self.human, self.period = driver, human, period
        self.stop_event = threading.Event()
        self.sent = 0
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        k, began = 0, time.monotonic()
        while not self.stop_event.is_set():
            delay = began + k * self.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            x, y = self.human[k % len(self.human)]
            self.driver.pose(self.driver.now_ns(), x, y)
            k += 1
            self.sent = k

    def __enter__(self) -> Streamer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_event.set()
        self.thread.join()


def commands(gshape) -> dict[str, list[str]]:
    start = ", ".join(repr(float(p)) for p in gshape.robot[0])
    return {
        "hdb_recogniser": node_command("recogniser", "--ros-args", "-p", f"model_path:={gshape.model}"),
        "hdb_synthesiser": node_command("synthesiser", "--ros-args", *LIMITS),
        "hdb_sim_robot": node_command("sim_robot", "--ros-args", "-p", f"initial_positions:=[{start}]"),
    }


OUTPUT = {"hdb_recogniser": "/hdb/robot_path", "hdb_synthesiser": "/joint_trajectory", "hdb_sim_robot": "/joint_states"}
# A killed node is restarted this long after the kill (a supervisor's restart delay), within the peers'
# 5 s lease: the resume times are measured on that restart. Sooner is another test: restarted at once,
# the synthesiser's first trajectory came over 1 s after it was ready in 3 of 6 runs of this test
# alone; restarted some 0.8 s after, 3 of 9 runs of this file needed a rerun (once the restarted
# recogniser heard no pose for 30 s). At 1.5 s, none of 6 did.
DOWN = 1.5


# Resuming within a second rests on DDS discovery: the restarted synthesiser must find three peers.
# In unloaded clean-clone runs of 2026-12-13 its first attempt missed the second in 3 of 4 runs
# (1.17 and 1.47 s; the faster discovery profile did not cure it), while five runs on a loaded
# machine and 20 runs of this test alone took 0.07-0.54 s. Its first path was what came late: the
# profile's 0.1 s writer heartbeat (config/fastdds_localhost.xml) halved the median wait (0.32 ->
# 0.17 s over 12 runs, at most 0.64 -> 0.43 s). A run is still tried up to three times.
@pytest.mark.flaky(reruns=2)
def test_nodes_killed_and_restarted_while_poses_stream_resume_and_the_others_keep_running(gshape, tmp_path, tally):
    nodes = commands(gshape)
    resume = {}
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        for name, command in nodes.items():
            group.start(name, command)
        for name in nodes:
            wait_for_log(group, name, "ready")
        driver.wait_for(lambda: driver.node.count_publishers("/joint_trajectory") >= 1, what="the synthesiser")
        with Streamer(driver, gshape.human, gshape.period):
            driver.wait_for(lambda: driver.count("/joint_trajectory") > 50, 30, "trajectories flowing")
            for victim in nodes:
                others = [n for n in nodes if n != victim]
                group.children[victim].send_signal(signal.SIGKILL)
                group.children[victim].wait(30)
                killed = driver.now_ns()
                # The others carry on with what they can still do: more than 20 messages from 0.5 s on.
                for topic in ("/hdb/robot_path", "/joint_states"):
                    if OUTPUT[victim] != topic:
                        driver.wait_for(
                            lambda t=topic, s=killed + 500_000_000: len(driver.since(t, s)) > 20,
                            30,
                            f"{topic} going on after {victim} was killed",
                        )
                assert all(group.alive(n) for n in others), (
                    f"{victim} killed: {[n for n in others if not group.alive(n)]}"
                )
                if victim == "hdb_sim_robot":  # no trajectory from an unknown start, and it says why
                    wait_for_log(group, "hdb_synthesiser", "joint_states is stale", timeout=10)
                    # The last joint state was measured before the kill: no trajectory answers a pose
                    # later than max_joint_state_age (0.5 s) after it, however late anything arrives.
                    late = [r for r in driver.since("/joint_trajectory", killed) if r.stamp_ns > killed + 600_000_000]
                    assert not late, f"{len(late)} trajectories answer poses sent after the robot died"
                time.sleep(max(0.0, DOWN - (driver.now_ns() - killed) / 1e9))  # the rest of the down time
                group.start(victim, nodes[victim])
                started = driver.now_ns()
                ready = log_time(group, victim, "ready")
                topic = OUTPUT[victim]
                driver.wait_for(lambda t=topic, s=started: driver.since(t, s), 30, f"{victim} output after restart")
                first = driver.since(topic, started)[0].received_ns
                driver.wait_for(
                    lambda s=started: driver.since("/joint_trajectory", s), 30, f"trajectories after {victim} restart"
                )
                resume[victim] = ((first - ready) / 1e9, (first - started) / 1e9)
                assert all(group.alive(n) for n in nodes)
        for name in nodes:
            assert group.stop(name) == 0, group.log(name)
        counts = recogniser_counts(group.log("hdb_recogniser", 40))
    lost = unaccounted(counts)
    for victim, (from_ready, from_start) in resume.items():
        tally.figure(
            f"{victim} restart: output resumed", f"{from_ready:.2f} s after ready, {from_start:.2f} s after launch"
        )
    invalid = []
    for received in driver.since("/joint_trajectory", 0):
        names, times, positions, velocities = received.trajectory()
        invalid += check_joint_trajectory(names, times, positions, velocities, controller_joints=("joint_1", "joint_2"))
        if np.abs(velocities).max() > 200.0 * (1 + 1e-6):
            invalid.append("over the speed limit")
    assert invalid == []
    tally.lost("updates of the restarted recogniser neither answered nor superseded", lost)
    for victim, (from_ready, _) in resume.items():
        assert from_ready <= 1.0, f"{victim} resumed {from_ready:.2f} s after it was ready"
        tally.fault(f"{victim} SIGKILL and restart while poses stream")


def test_nodes_stopped_by_sigint_or_sigterm_while_poses_stream_exit_cleanly(gshape, tmp_path, tally):
    """A stop signal can land anywhere, also inside rclpy taking a message: exit code 0, counts said."""
    nodes = {name: command for name, command in commands(gshape).items() if name != "hdb_sim_robot"}
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        for round_, sig in enumerate((signal.SIGINT, signal.SIGTERM, signal.SIGINT, signal.SIGTERM)):
            for name, command in nodes.items():
                group.start(name, command)
            for name in nodes:
                wait_for_log(group, name, "ready", timeout=60)
            driver.wait_for_subscribers(driver.pose_pub)
            began = driver.now_ns()
            with Streamer(driver, gshape.human, 0.001):
                driver.wait_for(lambda s=began: len(driver.since("/hdb/robot_path", s)) > 50, 30, "paths")
                for name in nodes:
                    group.children[name].send_signal(sig)
                codes = {name: group.children[name].wait(10) for name in nodes}
            assert codes == dict.fromkeys(nodes, 0), (round_, sig, {n: group.log(n, 20) for n in nodes})
            assert unaccounted(recogniser_counts(group.log("hdb_recogniser", 40))) == 0
            assert "trajectories published" in group.log("hdb_synthesiser", 20)
            tally.fault(f"{signal.Signals(sig).name} while 1 kHz poses stream (clean exit)")


def reads(pid: int, path: Path) -> bool:
    """Whether process ``pid`` has ``path`` open (Linux)."""
    try:
        return any(os.readlink(f"/proc/{pid}/fd/{fd}") == str(path) for fd in os.listdir(f"/proc/{pid}/fd"))
    except OSError:  # a descriptor closed meanwhile
        return False


@pytest.fixture
def huge(tmp_path):
    """A 1 TiB model file, sparse (no disk used): hashing it takes minutes."""
    path = tmp_path / "huge.hdb"
    with open(path, "wb") as handle:
        handle.truncate(1 << 40)
    yield path
    path.unlink()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_recogniser_stopped_while_it_hashes_an_announced_model_exits_without_waiting_for_the_hash(
    gshape, group, domain, huge, tally, sig
):
    """The loader thread hashed on, and the process exited once the hash had ended (7.5 s after SIGINT
    for a 4 GB file; this sparse 1 TiB one takes minutes), then logged "loading model" after its
    closing line. The hash now stops within one block: exit 0, the closing line last."""
    command = node_command("recogniser", "--ros-args", "-p", f"model_path:={gshape.model}")
    child = group.start("hdb_recogniser", command)
    wait_for_log(group, "hdb_recogniser", "ready")
    with Driver(domain) as driver:
        driver.wait_for_subscribers(driver.model_pub)
        driver.announce(str(huge))
        driver.wait_for(lambda: reads(child.pid, huge), 30, "the recogniser hashing the announced file")
    child.send_signal(sig)
    code = child.wait(30)  # a guard against the hang only: it exits within the stop check's 0.2 s
    log = group.log("hdb_recogniser", 200)
    assert code == 0 and "Traceback" not in log, log
    assert "window updates" in log.splitlines()[-1], log  # the closing line: nothing after it
    assert "huge.hdb" not in log, log  # neither loading nor refused
    tally.fault(f"recogniser {signal.Signals(sig).name} while hashing an announced model")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_recogniser_stopped_while_it_loads_its_model_path_at_start_exits_without_waiting_for_it(
    group, huge, tally, sig
):
    """Start-up waits for ``model_path`` to load, before ``spin`` can act on a stop: the stop waited
    for the whole load. It now abandons it: exit 0."""
    child = group.start("hdb_recogniser", node_command("recogniser", "--ros-args", "-p", f"model_path:={huge}"))
    # No node to hear from yet: it is still being made.
    until(lambda: reads(child.pid, huge) or child.poll() is not None, 60, interval=0.05)
    assert child.poll() is None and reads(child.pid, huge), group.log("hdb_recogniser", 50)
    child.send_signal(sig)
    code = child.wait(30)  # a guard against the wait only: it exits within the stop check's 0.2 s
    log = group.log("hdb_recogniser", 200)
    assert code == 0 and "Traceback" not in log, log
    assert "ready" not in log and "refused" not in log, log
    tally.fault(f"recogniser {signal.Signals(sig).name} while loading model_path at start")


STOP_UNDER_THE_CONTEXT_LOCK = """
import os, signal, rclpy
from rclpy.signals import SignalHandlerOptions
from hdb_collab.core.stop_signals import stop_on_signals
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
with stop_on_signals() as requested:
    with rclpy.get_default_context()._lock:  # where the executor's Context.ok() holds it between callbacks
        os.kill(os.getpid(), signal.SIGTERM)  # the handler runs here, before the next line
        inside = requested.is_set()
    print(inside, requested.is_set(), rclpy.ok())
"""


def test_a_stop_signal_landing_while_the_context_lock_is_held_is_recorded_not_deadlocked():
    """The handler once shut the context down itself and hung for good when it ran inside
    ``Context.ok()`` (2 of 40 stops of a busy node); it only records the request now."""
    done = subprocess.run(
        [sys.executable, "-c", STOP_UNDER_THE_CONTEXT_LOCK], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "True", "True"]  # recorded at once; the context is left to spin


SECOND_STOP_WHILE_THE_HANDLER_RUNS = """
import os, signal, sys, rclpy
from rclpy.signals import SignalHandlerOptions
from hdb_collab.core.stop_signals import stop_on_signals
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
with stop_on_signals() as requested:
    handler, sent = signal.getsignal(signal.SIGTERM).__code__, []

    def inside(frame):
        while frame is not None and frame.f_code is not handler:
            frame = frame.f_back
        return frame is not None

    def trace(frame, event, arg):  # at every line the handler runs, and what it calls, another signal lands
        if not inside(frame):
            return None
        if event == "line" and len(sent) < 50:
            sent.append(frame.f_code.co_name)
            os.kill(os.getpid(), signal.SIGINT)
        return trace

    sys.settrace(trace)
    os.kill(os.getpid(), signal.SIGTERM)
    sys.settrace(None)
    print(len(sent) > 1, requested.is_set(), rclpy.ok())
"""


class Stopped(BaseException):
    pass


def test_a_stop_signal_raises_once_inside_raising_and_is_only_recorded_outside():
    """The builder's build ends at once on a stop (``raising``); its write and announcement only
    record it. The first signal's number is kept for the exit code."""
    with stop_on_signals() as requested:
        with pytest.raises(Stopped) as raised:
            with requested.raising(Stopped):
                os.kill(os.getpid(), signal.SIGTERM)  # the handler runs here and raises
                pytest.fail("the stop did not raise")
        os.kill(os.getpid(), signal.SIGINT)  # outside: recorded only
        assert raised.value.args == (signal.SIGTERM,) and requested.is_set() and requested.signum == signal.SIGTERM
    with stop_on_signals() as requested:
        os.kill(os.getpid(), signal.SIGINT)  # before: raised as the build begins
        with pytest.raises(Stopped) as raised:
            with requested.raising(Stopped):
                pytest.fail("a stop received before did not raise")
        assert raised.value.args == (signal.SIGINT,)


def test_a_second_stop_signal_landing_while_the_handler_runs_is_recorded_not_deadlocked():
    """Two signals close together (SIGINT and SIGTERM 0-100 us apart) once hung the node in 3 of 100
    stops: the second ran the handler again inside the first, which held ``threading.Event``'s lock."""
    try:
        done = subprocess.run(
            [sys.executable, "-c", SECOND_STOP_WHILE_THE_HANDLER_RUNS], capture_output=True, text=True, timeout=60
        )
    except subprocess.TimeoutExpired:
        pytest.fail("the handler, run again while it ran, waited for good")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "True", "True"]


# --- models announced while the recogniser is busy -------------------------------------------


def wait_for_a_path_of(driver: Driver, name: str, models: dict[str, np.ndarray], since_ns: int) -> None:
    """Wait until a path received after ``since_ns`` comes from model ``name`` (``source_of``)."""
    looked = 0

    def found() -> bool:
        nonlocal looked
        paths = driver.since("/hdb/robot_path", since_ns)
        new, looked = paths[looked:], len(paths)
        return any(source_of(r.trajectory()[2], models) == name for r in new)

    driver.wait_for(found, 30, f"a path from model {name}")


def test_models_announced_while_the_recogniser_is_busy_swap_between_updates(gshape, group, domain, tmp_path, tally):
    demos, _ = demonstrations_from_bags(bag_folders([BAGS / "Trapezoid_Worm"])[:6])
    other = HierarchicalDatabase(DatabaseConfig(max_levels=6, kmeans_restarts=1)).fit(demos).save(tmp_path / "b.hdb")
    models = {"a": robot_means(gshape.db), "b": robot_means(HierarchicalDatabase.load(other))}
    recogniser = node_command("recogniser", "--ros-args", "-p", f"model_path:={gshape.model}", "-p", "max_cost:=0.0")
    group.start("hdb_recogniser", recogniser)
    wait_for_log(group, "hdb_recogniser", "ready")
    announcements = [(other, "b"), (gshape.model, "a"), (other, "b")]
    with Driver(domain) as driver:
        driver.wait_for_subscribers(driver.pose_pub)
        driver.wait_for_subscribers(driver.model_pub)
        with Streamer(driver, gshape.human, 0.001):  # 1 kHz until every announced model has answered
            driver.wait_for(lambda: driver.count("/hdb/robot_path") > 100, 30, "paths")
            for k, (path, name) in enumerate(announcements):
                announced = driver.now_ns()
                driver.announce(str(path))
                wait_for_log(group, "hdb_recogniser", "using model", timeout=30, count=k + 2)
                wait_for_a_path_of(driver, name, models, announced)
        sources = [source_of(r.trajectory()[2], models) for r in driver.since("/hdb/robot_path", 0)]
    assert group.stop("hdb_recogniser") == 0
    counts = recogniser_counts(group.log("hdb_recogniser", 40))
    assert "mixed" not in sources, "a path mixes two models: a swap happened mid-update"
    switches = [k for k in range(1, len(sources)) if sources[k] != sources[k - 1]]
    assert [sources[0]] + [sources[k] for k in switches] == ["a", "b", "a", "b"], switches
    tally.lost(
        "updates around the swaps neither answered nor superseded",
        unaccounted(counts),
    )
    tally.figure("swaps while streaming 1 kHz poses", f"{len(switches)} swaps, {counts['superseded']} superseded")
    for _ in switches:
        tally.fault("model announced while the recogniser is busy (swap between updates)")
