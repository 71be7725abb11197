"""Bad model files announced to a real hdb_recogniser: each refused precisely, the model in use kept.

Started with an unusable model the node stays up, says so (log and ``/diagnostics``) and waits; a
good announcement then gives it a model, and the bad ones after it leave that model in use (the
poses streamed after each are still answered, by it).
"""

from __future__ import annotations

import io
import json
import os
import pickle
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from hdb_collab.core import DatabaseConfig, HierarchicalDatabase, model_file
from hdb_collab.core.model_file import file_sha256
from hdb_collab.live.processes import ProcessGroup, node_command, ros_domain
from test.conftest import synthetic_demos
from test.core.test_model_file import header_of, npy_bytes, rewrite, set_header
from test.nodes.conftest import wait_for_log
from test.reliability.driver import Driver

JOINTS = ["joint_1", "joint_2"]


def truncated(good: Path, out: Path) -> None:
    out.write_bytes(good.read_bytes()[: good.stat().st_size // 2])


def corrupted(good: Path, out: Path) -> None:
    data = bytearray(good.read_bytes())
    data[len(data) // 2] ^= 0x10
    out.write_bytes(bytes(data))


def tampered_arrays(good: Path, out: Path) -> None:
    shutil.copy(good, out)

    def change(members):
        human = np.load(io.BytesIO(members["human.npy"]))
        human[10, 0] += 0.5
        members["human.npy"] = npy_bytes(human)

    rewrite(out, change)


def tampered_header(good: Path, out: Path) -> None:
    shutil.copy(good, out)

    def change(members):
        header = header_of(members)
        header["t_D"] = header["t_D"] * 2
        set_header(members, header)

    rewrite(out, change)


def newer_version(good: Path, out: Path) -> None:
    shutil.copy(good, out)

    def change(members):
        header = header_of(members)
        header["version"] = model_file.VERSION + 1
        set_header(members, header)

    rewrite(out, change)


def pickled(good: Path, out: Path) -> None:
    out.write_bytes(pickle.dumps({"levels": 3}))


def not_a_model(good: Path, out: Path) -> None:
    out.write_text(json.dumps({"format": "something else"}))


def fifo(good: Path, out: Path) -> None:
    os.mkfifo(out)  # opened for reading, it blocks until a writer comes


def endless(good: Path, out: Path) -> None:
    out.symlink_to("/dev/zero")  # read, it never ends


def other_joints(good: Path, out: Path) -> None:
    HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=4)).fit(synthetic_demos(3)).save(out)


BAD_MODELS = {
    "missing file": (None, r"missing.hdb': model file .*missing.hdb does not exist"),
    "a FIFO": (fifo, r"a_FIFO.hdb is a FIFO \(named pipe\), not a regular file"),
    "/dev/zero": (endless, r"dev_zero.hdb is a character device, not a regular file"),
    "truncated": (truncated, r"truncated or corrupt"),
    "corrupted byte": (corrupted, r"truncated or corrupt"),
    "tampered arrays": (tampered_arrays, r"checksum mismatch, the arrays are not the ones saved"),
    "tampered header": (tampered_header, r"header checksum mismatch"),
    "newer version": (newer_version, rf"format version {model_file.VERSION + 1}, newer than this hdb_collab reads"),
    "pickle": (pickled, r"pickled"),
    "not a model": (not_a_model, r"is not an hdb_collab model: not an .npz archive"),
    "built for other joints": (
        other_joints,
        r"is built for joints \['j1', 'j2'\], the robot has \['joint_1', 'joint_2'\]",
    ),
}


@pytest.fixture(scope="module")
def bad_models(gshape, tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad_models")
    made = {}
    for kind, (make, pattern) in BAD_MODELS.items():
        path = folder / f"{re.sub(r'[ /]+', '_', kind).strip('_')}.hdb"
        if kind == "missing file":
            path = folder / "missing.hdb"
        if make is not None:
            make(gshape.model, path)
        made[kind] = (path, pattern)
    return made


@pytest.fixture(scope="module")
def rig(bad_models, tmp_path_factory):
    logs = tmp_path_factory.mktemp("models")
    corrupt, _ = bad_models["corrupted byte"]
    with ros_domain() as domain, ProcessGroup(domain, logs) as group, Driver(domain) as driver:
        driver.keep_joints(JOINTS, [0.0, 0.0])
        group.start(
            "hdb_recogniser",
            node_command("recogniser", "--ros-args", "-p", f"model_path:={corrupt}", "-p", "diagnostics_period:=0.2"),
        )
        wait_for_log(group, "hdb_recogniser", "ready: model None")
        driver.wait_for_subscribers(driver.model_pub)
        driver.wait_for_subscribers(driver.pose_pub)
        yield group, driver
        driver.keep_joints(None)


def refusals(group) -> int:
    return len(re.findall(r"model refused", group.log_path("hdb_recogniser").read_text()))


def announce_and_expect_refusal(group, driver, path: Path, pattern: str) -> str:
    count = refusals(group)
    driver.announce(str(path))
    wait_for_log(group, "hdb_recogniser", "model refused", timeout=30, count=count + 1)
    line = re.findall(r"model refused .*", group.log_path("hdb_recogniser").read_text())[-1]
    assert re.search(pattern, line), line
    return line


def test_started_with_a_corrupt_model_it_stays_up_and_waits(rig, bad_models, tally):
    group, driver = rig
    log = group.log_path("hdb_recogniser").read_text()
    assert re.search(r"model refused \(no model in use, waiting for an announcement\): .*truncated or corrupt", log)
    assert "no usable model: waiting for one to be announced on hdb/model" in log
    since = driver.now_ns()
    driver.wait_for(lambda: driver.status("hdb_recogniser", since) is not None, 10, "diagnostics")
    status = driver.status("hdb_recogniser", since)
    assert status.level == DiagnosticStatus.ERROR and status.message.startswith("no usable model")
    driver.stream(np.zeros((20, 2)), 0.005)  # poses without a model: said, not a crash
    wait_for_log(group, "hdb_recogniser", "no model loaded: set model_path or announce one")
    assert group.alive("hdb_recogniser")
    tally.bad_input("model file: corrupt at start (node waits)")


def test_bad_announcements_without_a_model_in_use_are_refused(rig, bad_models, tally):
    group, driver = rig
    for kind in ("truncated", "a FIFO", "newer version", "built for other joints"):
        path, pattern = bad_models[kind]
        line = announce_and_expect_refusal(group, driver, path, pattern)
        assert "no model in use, waiting for an announcement" in line
        tally.bad_input(f"model file: {kind} (no model in use)")
    assert group.alive("hdb_recogniser")


def test_a_good_announcement_is_used_and_bad_ones_after_it_keep_it(rig, bad_models, gshape, tally):
    group, driver = rig
    driver.announce(str(gshape.model))
    wait_for_log(group, "hdb_recogniser", f"using model {gshape.model}")
    sha, changed = file_sha256(gshape.model), 0
    for kind, (path, pattern) in bad_models.items():
        line = announce_and_expect_refusal(group, driver, path, pattern)
        assert f"keeping {gshape.model}" in line, line
        since = driver.now_ns()
        stamps = driver.stream(gshape.human[100:160], gshape.period)
        driver.wait_for(
            lambda s=set(stamps), t=since: sum(r.stamp_ns in s for r in driver.since("/hdb/robot_path", t)) >= 20,
            10,
            f"answers from the kept model after the {kind} announcement",
        )
        # A status sent after the answers: an empty one (none yet) had passed for the model kept.
        _, values = driver.wait_for_status("hdb_recogniser", lambda v: "model_sha256" in v, since, what="diagnostics")
        changed += values["model_sha256"] != sha
        tally.bad_input(f"model file: {kind} (model in use kept)")
    tally.lost("the model in use changed by a refused announcement", changed)
    assert changed == 0


def test_a_model_path_that_is_no_regular_file_is_refused_at_start_and_at_runtime(bad_models, gshape, tmp_path, tally):
    path, pattern = bad_models["a FIFO"]
    with ros_domain() as domain, ProcessGroup(domain, tmp_path / "logs") as group, Driver(domain) as driver:
        group.start("hdb_recogniser", node_command("recogniser", "--ros-args", "-p", f"model_path:={path}"))
        wait_for_log(group, "hdb_recogniser", "ready: model None", timeout=30)
        assert re.search(
            r"model refused \(no model in use, waiting for an announcement\): .*" + pattern,
            group.log_path("hdb_recogniser").read_text(),
        )
        (result,) = driver.set_parameters("hdb_recogniser", {"model_path": str(gshape.model)})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", f"using model {gshape.model}")
        (result,) = driver.set_parameters("hdb_recogniser", {"model_path": str(path)})
        assert result.successful, result.reason
        wait_for_log(group, "hdb_recogniser", rf"model refused \(keeping {re.escape(str(gshape.model))}\): .*{pattern}")
        # refused as a whole: model_path names the model in use again (it had been left naming the FIFO)
        wait_for_log(group, "hdb_recogniser", re.escape(f"parameter change set back to model_path '{gshape.model}'"))
        assert group.alive("hdb_recogniser")
    tally.bad_input("model file: a FIFO as model_path (at start and at runtime)")
