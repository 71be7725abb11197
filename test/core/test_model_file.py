import errno
import hashlib
import io
import json
import os
import re
import stat
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hdb_collab.core import (
    DatabaseConfig,
    HierarchicalDatabase,
    ModelFileError,
    Recogniser,
    RecognitionConfig,
    model_file,
)
from hdb_collab.core.cancel import Cancelled, cancellable
from test.conftest import assert_same_levels

DATA = Path(__file__).parents[1] / "data"


@pytest.fixture
def saved(database, tmp_path):
    return database.save(tmp_path / "model.hdb")


def rewrite(path, change):
    """Re-pack a model's npz members after ``change(members: dict[str, bytes])``."""
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    change(members)
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)


def npy_bytes(array, allow_pickle=False):
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=allow_pickle)
    return buffer.getvalue()


def header_of(members):
    return json.loads(np.load(io.BytesIO(members["header.npy"])).tobytes().decode())


def set_header(members, header):
    members["header.npy"] = npy_bytes(np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))


def _with_consistent_checksums(members, header):
    arrays = {n[:-4]: np.load(io.BytesIO(d)) for n, d in members.items() if n != "header.npy"}
    header["checksum"] = model_file.arrays_checksum(arrays)
    header[model_file.HEADER_CHECKSUM] = model_file.header_checksum(header)
    set_header(members, header)


def test_round_trip_is_exact(database, saved, demos):
    loaded = HierarchicalDatabase.load(saved)
    assert loaded.depth == database.depth
    assert loaded.config == database.config
    assert (loaded.t_D, loaded.human_axes, loaded.joint_names, loaded.demo_names) == (
        database.t_D,
        database.human_axes,
        database.joint_names,
        database.demo_names,
    )
    np.testing.assert_array_equal(loaded.scaler.mean, database.scaler.mean)
    assert_same_levels(loaded, database)
    results = []
    for db in (database, loaded):
        rec = Recogniser(db, RecognitionConfig())
        for state in demos[1].human[40:44]:
            rec.observe(state)
        results.append(rec.recognise())
    np.testing.assert_array_equal(results[0].human_path, results[1].human_path)
    np.testing.assert_array_equal(results[0].robot_path.points, results[1].robot_path.points)


def test_saving_twice_writes_identical_bytes(database, tmp_path):
    a = database.save(tmp_path / "a.hdb").read_bytes()
    b = database.save(tmp_path / "b.hdb").read_bytes()
    assert a == b


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        HierarchicalDatabase.load(tmp_path / "nothing.hdb")


@pytest.mark.parametrize(
    ("make", "kind"),
    [
        (os.mkfifo, r"a FIFO \(named pipe\)"),  # open() blocks until a writer comes
        (lambda path: path.symlink_to("/dev/zero"), "a character device"),  # reading never ends
        (os.mkdir, "a folder"),
    ],
)
def test_what_is_no_regular_file_is_refused_before_it_is_read(make, kind, tmp_path):
    path = tmp_path / "model.hdb"
    make(path)
    for read in (HierarchicalDatabase.load, model_file.model_sha256):
        with pytest.raises(ModelFileError, match=rf"model file {path} is {kind}, not a regular file"):
            read(path)


def test_a_model_file_the_system_fails_to_read_is_named_as_such(saved, monkeypatch):
    """An I/O error reading a model was a bare OSError (at its first bytes: the recogniser's loader
    caught only ModelFileError), or past them "truncated or corrupt (BadZipFile: File is not a zip
    file)": zipfile takes any OSError for a file that is no zip."""
    failing = Path("/proc/self/mem")  # a regular file whose read at offset 0 fails with EIO
    for read in (HierarchicalDatabase.load, model_file.model_sha256):
        with pytest.raises(ModelFileError, match=rf"^model file {failing} cannot be read: Input/output error$"):
            read(failing)

    class FailingDisk(io.BytesIO):
        """The model's bytes, every read but at the start failing as a failing disk's does."""

        def readinto(self, buffer):
            if self.tell() > 0:
                raise OSError(errno.EIO, os.strerror(errno.EIO))
            return super().readinto(buffer)

    monkeypatch.setattr(model_file, "open_model", lambda path: FailingDisk(Path(path).read_bytes()))
    with pytest.raises(ModelFileError, match=rf"^model file {saved} cannot be read: Input/output error$"):
        HierarchicalDatabase.load(saved)


def test_a_model_file_the_user_may_not_read_is_named_as_such(saved):
    saved.chmod(0)
    if os.access(saved, os.R_OK):
        pytest.skip(f"chmod 000 does not stop euid {os.geteuid()} reading (root reads anyway)")
    for read in (HierarchicalDatabase.load, model_file.model_sha256):
        with pytest.raises(ModelFileError, match=rf"^model file {saved} cannot be read: Permission denied$"):
            read(saved)


def test_the_sha_of_a_model_is_that_of_its_bytes(saved, tmp_path):
    """Both read in blocks of ``BLOCK`` bytes: a file of two and a half blocks checks the last, partial one."""
    large = tmp_path / "large.hdb"
    large.write_bytes(np.random.default_rng(0).bytes(5 * model_file.BLOCK // 2))
    for path in (saved, large):
        expected = hashlib.sha256(path.read_bytes()).hexdigest()
        assert model_file.model_sha256(path) == expected and model_file.file_sha256(path) == expected


def counting_stop(after: int | None):
    """A stop check that turns true at its ``after``-th call (never, for None); ``calls`` counts them."""

    def stop() -> bool:
        stop.calls += 1
        return after is not None and stop.calls > after

    stop.calls = 0
    return stop


def test_a_stopped_read_raises_cancelled_at_every_check_and_never_yields_a_model(database, saved):
    """The recogniser stops its loader between blocks when it shuts down: a load stopped at any check
    must end in ``Cancelled``, not a model (half-read) nor a ``ModelFileError`` (the file is fine)."""
    whole = counting_stop(None)
    with cancellable(whole):
        loaded = HierarchicalDatabase.load(saved)
    assert loaded.parameters() == database.parameters() and np.array_equal(loaded.human, database.human)
    assert whole.calls > 2  # the reads and the arrays' checksum are checked along the way
    for after in range(whole.calls):
        with pytest.raises(Cancelled, match="the model read stopped"), cancellable(counting_stop(after)):
            model_file.load(saved)
    hashed = counting_stop(None)
    with cancellable(hashed):
        sha = model_file.model_sha256(saved)
    assert sha == model_file.file_sha256(saved) and hashed.calls > 1
    for after in range(hashed.calls):
        with pytest.raises(Cancelled, match="the model read stopped"), cancellable(counting_stop(after)):
            model_file.model_sha256(saved)


def test_hashing_a_huge_file_stops_within_a_block_of_the_stop(tmp_path):
    """A sparse file of 1 TiB (no disk used) would take minutes to hash: stopped after 3 blocks, 3 are read."""
    huge = tmp_path / "huge.hdb"
    with open(huge, "wb") as handle:
        handle.truncate(1 << 40)
    try:
        stop = counting_stop(3)
        with pytest.raises(Cancelled), cancellable(stop):
            model_file.model_sha256(huge)
        assert stop.calls == 4
    finally:
        huge.unlink()


def test_truncated_file(saved):
    data = saved.read_bytes()
    saved.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="truncated or corrupt"):
        HierarchicalDatabase.load(saved)


def test_flipped_byte_in_the_arrays(saved):
    data = bytearray(saved.read_bytes())
    with zipfile.ZipFile(saved) as archive:
        info = archive.getinfo("human.npy")
    position = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200
    data[position] ^= 0x40
    saved.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="corrupt"):
        HierarchicalDatabase.load(saved)


def test_tampered_array_with_a_valid_zip_fails_the_checksum(saved):
    def change(members):
        human = np.load(io.BytesIO(members["human.npy"]))
        human[3, 1] += 1.0
        members["human.npy"] = npy_bytes(human)

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match="checksum mismatch"):
        HierarchicalDatabase.load(saved)


def test_newer_version_is_refused(saved):
    def change(members):
        header = header_of(members)
        header["version"] = model_file.VERSION + 1
        set_header(members, header)

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match=f"format version {model_file.VERSION + 1}, newer"):
        HierarchicalDatabase.load(saved)


def test_a_tampered_header_fails_the_header_checksum(saved):
    def change(members):
        header = header_of(members)
        header["joint_names"] = ["shoulder", "elbow"]  # the arrays are untouched: only the header knows
        set_header(members, header)

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match="header checksum mismatch"):
        HierarchicalDatabase.load(saved)


def test_a_version_2_header_without_its_checksum_is_refused(saved):
    def change(members):
        header = header_of(members)
        del header[model_file.HEADER_CHECKSUM]
        set_header(members, header)

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match="lacks 'header_checksum'"):
        HierarchicalDatabase.load(saved)


def test_the_human_frame_is_stored(demos, tmp_path):
    db = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=3)).fit(demos[:2], human_frame="world")
    loaded = HierarchicalDatabase.load(db.save(tmp_path / "m.hdb"))
    assert loaded.human_frame == "world"
    assert model_file.read_header(tmp_path / "m.hdb")["version"] == 2


def test_a_version_1_file_still_loads_with_an_unknown_frame():
    # Written by hdb_collab before version 2 (commit e1827a2): 3 synthetic demos, 4 levels.
    db = HierarchicalDatabase.load(DATA / "model_v1.hdb")
    assert model_file.read_header(DATA / "model_v1.hdb")["version"] == 1
    assert db.human_frame == "" and db.joint_names == ("j1", "j2") and db.depth == 4


def test_missing_array_is_named(saved):
    rewrite(saved, lambda members: members.pop("level2_labels.npy"))
    with pytest.raises(ModelFileError, match=r"missing array\(s\) \['level2_labels'\]"):
        HierarchicalDatabase.load(saved)


def test_a_pickle_inside_is_refused_not_unpickled(saved):
    class Boom:
        def __reduce__(self):
            return (os.system, ("touch /tmp/hdb_collab_pickle_ran",))

    def change(members):
        members["evil.npy"] = npy_bytes(np.array([Boom()], dtype=object), allow_pickle=True)

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match="pickled"):
        HierarchicalDatabase.load(saved)
    assert not os.path.exists("/tmp/hdb_collab_pickle_ran")


def test_a_plain_pickle_file_is_refused(tmp_path):
    import pickle

    path = tmp_path / "model.hdb"
    path.write_bytes(pickle.dumps({"levels": 3}))
    with pytest.raises(ModelFileError, match="pickled"):
        HierarchicalDatabase.load(path)


def test_inconsistent_shapes_are_named(saved):
    def change(members):
        labels = np.load(io.BytesIO(members["level3_labels.npy"]))
        members["level3_labels.npy"] = npy_bytes(labels[:-1])
        _with_consistent_checksums(members, header_of(members))

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match="'level3_labels' has shape"):
        HierarchicalDatabase.load(saved)


def test_a_crash_during_save_leaves_the_previous_file_intact(database, saved, monkeypatch, tmp_path):
    before = saved.read_bytes()

    def crash(handle, **arrays):
        handle.write(b"PK\x03\x04 half a model")
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(model_file.np, "savez", crash)
    with pytest.raises(OSError, match="simulated"):
        database.save(saved)
    assert saved.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.hdb"]
    monkeypatch.undo()
    HierarchicalDatabase.load(saved)


def test_saving_into_a_missing_folder_is_a_clear_error(database, tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        database.save(tmp_path / "no" / "model.hdb")


def test_a_file_that_is_no_archive_is_named_as_such(tmp_path):
    (tmp_path / "empty.hdb").write_bytes(b"")
    (tmp_path / "text.hdb").write_text('{"format": "hdb_collab.model"}')
    with pytest.raises(ModelFileError, match="is empty"):
        HierarchicalDatabase.load(tmp_path / "empty.hdb")
    with pytest.raises(ModelFileError, match="not an .npz archive"):
        HierarchicalDatabase.load(tmp_path / "text.hdb")
    np.save(tmp_path / "bare.npy", np.zeros(3))  # was "truncated or corrupt (TypeError: ...)"
    with pytest.raises(ModelFileError, match=r"bare\.npy is a bare \.npy array, not an \.npz model"):
        HierarchicalDatabase.load(tmp_path / "bare.npy")


def test_a_saved_model_is_readable_as_the_umask_allows_and_a_replaced_one_keeps_its_mode(database, tmp_path):
    """Renamed from a private temporary file, every model was mode 0600 whatever the umask: a node
    running as another user (or in another container) could not read it."""
    old = os.umask(0o022)
    try:
        new = database.save(tmp_path / "new.hdb")
        assert stat.S_IMODE(new.stat().st_mode) == 0o644
        new.chmod(0o640)  # the user's choice for that file
        database.save(new)
        assert stat.S_IMODE(new.stat().st_mode) == 0o640
        os.umask(0o077)
        assert stat.S_IMODE(database.save(tmp_path / "private.hdb").stat().st_mode) == 0o600
    finally:
        os.umask(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.hdb", "private.hdb"]


def test_a_garbled_array_header_inside_a_valid_zip_is_refused(saved):
    # Found by the fuzzer: numpy's .npy header parser raises SyntaxError for a broken shape tuple.
    def change(members):
        data = bytearray(members["human.npy"])
        start = data.index(b"'shape': (") + len(b"'shape': (")
        data[data.index(b")", start)] = ord("(")
        members["human.npy"] = bytes(data)

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match="truncated or corrupt"):
        HierarchicalDatabase.load(saved)


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda h, m: h.update(t_D=True), "header 't_D' must be a positive number, got True"),
        (lambda h, m: h.update(levels=True), "header 'levels' must be a positive integer"),
        (lambda h, m: h["parameters"].update(min_node_size=2.5), "parameter 'min_node_size' must be int, got 2.5"),
        (lambda h, m: h["parameters"].update(seed="x"), "parameter 'seed' must be int, got 'x'"),
        (lambda h, m: h["parameters"].update(depth=3), "parameter 'depth' is not one of min_node_size"),
        (lambda h, m: h.update(joint_names=["a", "a"]), "header 'joint_names' names 'a' more than once"),
        (
            lambda h, m: m.update({"level2_labels.npy": npy_bytes(1 - np.load(io.BytesIO(m["level2_labels.npy"])))}),
            "'level3_labels' do not nest under level 2's nodes",
        ),
    ],
)
def test_a_header_or_tree_that_passes_its_checksums_but_makes_no_sense_is_named(saved, edit, reason):
    """Checksums catch damage; what a hand-edited (or foreign) file says is checked on its own."""

    def change(members):
        header = header_of(members)
        edit(header, members)
        _with_consistent_checksums(members, header)

    rewrite(saved, change)
    with pytest.raises(ModelFileError, match=re.escape(reason)):
        HierarchicalDatabase.load(saved)


def _set_element(name, index, value):
    """An edit of ``rewrite``'s members: element ``index`` of array ``name`` set to ``value``."""

    def edit(members):
        array = np.load(io.BytesIO(members[f"{name}.npy"]))
        array[index] = value
        members[f"{name}.npy"] = npy_bytes(array)

    return edit


def _re_signed(change):
    """``change``, then both checksums made to match the changed members, as a careful forger would."""

    def re_signed(members):
        change(members)
        _with_consistent_checksums(members, header_of(members))

    return re_signed


@pytest.mark.parametrize(
    ("name", "index", "value"),
    [
        ("human", (3, 1), np.nan),
        ("robot", (10, 0), np.inf),
        ("scaler_scale", 2, np.nan),
        ("scaler_mean", 0, -np.inf),
    ],
)
def test_a_non_finite_array_value_is_refused_naming_the_array_even_when_the_checksums_match(saved, name, index, value):
    """A file written by another tool (or re-signed by hand) passes both checksums: finiteness is
    checked on its own, or a NaN reaches recognition."""

    rewrite(saved, _re_signed(_set_element(name, index, value)))
    with pytest.raises(ModelFileError, match=re.escape(f"array {name!r} contains NaN or infinite values")):
        HierarchicalDatabase.load(saved)


@pytest.mark.parametrize(
    ("name", "index", "value", "bounds"),
    [
        ("level6_labels", 0, 28, "[0, 27]"),  # level 6 has 28 nodes: 28 indexes none of them
        ("level6_labels", 5, -1, "[0, 27]"),  # -1 would index the last node
        ("level3_parent", 3, 2, "[0, 1]"),  # level 2 has 2 nodes
        ("offsets", -1, 836, "[0, 835]"),  # 835 samples
    ],
)
def test_an_integer_array_value_out_of_range_is_refused_naming_the_array_and_range_even_when_the_checksums_match(
    database, saved, name, index, value, bounds
):
    assert database.depth == 6 and database.human.shape[0] == 835 and len(database.levels[5].parent) == 28

    rewrite(saved, _re_signed(_set_element(name, index, value)))
    with pytest.raises(ModelFileError, match=re.escape(f"array {name!r} has values outside {bounds}")):
        HierarchicalDatabase.load(saved)


def test_the_source_files_and_their_sha256_given_at_build_time_are_read_back_from_the_header(demos, tmp_path):
    """DESIGN.md 7: a model says which files it was built from, each with its SHA-256."""
    files = []
    for number in range(2):
        source = tmp_path / f"demo_{number}" / "demo_0.mcap"
        source.parent.mkdir()
        source.write_bytes(f"recorded bag {number}".encode())
        files.append(source)
    sources = {str(source): model_file.file_sha256(source) for source in files}
    assert list(sources.values()) == [hashlib.sha256(source.read_bytes()).hexdigest() for source in files]
    db = HierarchicalDatabase(DatabaseConfig(min_node_size=10, max_levels=3)).fit(demos[:2], sources=sources)
    path = db.save(tmp_path / "m.hdb")
    assert model_file.read_header(path)["sources"] == sources
    assert HierarchicalDatabase.load(path).sources == sources
