"""The ``.hdb`` model file: numpy arrays in an ``.npz`` plus a JSON header, never a pickle.

The file is written to a temporary file in the same folder, flushed, synced and renamed, so a crash
never leaves a half-written model. Loading checks format, version, every array's presence, dtype,
shape and finiteness and a SHA-256 checksum of the arrays, and says exactly what is wrong.

Versions: 1 holds the arrays' checksum only. 2 adds ``human_frame`` (the frame_id of the human
poses the model was built from) and ``header_checksum``, a SHA-256 over the rest of the header, so a
header changed by hand (joint names, period, frame) is refused like a changed array. Version 1
files still load, with an unknown frame (``""``).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import stat
import typing
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hdb_collab.core import cancel
from hdb_collab.core.atomic import write_atomically
from hdb_collab.core.demonstrations import first_repeated

if TYPE_CHECKING:
    from hdb_collab.core.database import HierarchicalDatabase

FORMAT = "hdb_collab.model"
VERSION = 2
HEADER = "header"
HEADER_CHECKSUM = "header_checksum"


class ModelFileError(ValueError):
    """A model file cannot be written or read; the message names the file and the problem."""


BLOCK = 1 << 20  # bytes a read takes between two ``cancel.check``s
READ = "the model read"  # what a stopped read's ``cancel.Cancelled`` names


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes (for the sources listed in the header)."""
    with open(path, "rb") as handle:
        return _sha256(handle)


def model_sha256(path: str | Path) -> str:
    """SHA-256 of a model file's bytes; what is not a regular file is refused, as ``load`` refuses it.

    Checks ``cancel`` before every block read: inside ``cancel.cancellable(stop)`` it raises
    ``Cancelled`` once ``stop()`` is true (a large file takes seconds to hash, and a node shutting
    down must not wait for it).
    """
    with open_model(path) as handle:
        try:
            return _sha256(handle)
        except OSError as error:
            raise _unreadable(path, error) from None


def _sha256(handle: typing.BinaryIO) -> str:
    digest = hashlib.sha256()
    while True:
        cancel.check(READ)
        block = handle.read(BLOCK)
        if not block:
            return digest.hexdigest()
        digest.update(block)


class _CancellableReader(io.RawIOBase):
    """A file whose every read first checks ``cancel`` (numpy reads an array in steps of 256 KiB), and
    whose read failing (an I/O error) is a ``ModelFileError`` saying so: zipfile and numpy turn it
    into "not a zip file", which read "truncated or corrupt"."""

    def __init__(self, path: str | Path, handle: typing.BinaryIO) -> None:
        super().__init__()
        self._path, self._handle = path, handle

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return self._handle.seek(offset, whence)

    def tell(self) -> int:
        return self._handle.tell()

    def readinto(self, buffer: bytearray | memoryview) -> int:
        cancel.check(READ)
        try:
            return self._handle.readinto(buffer)
        except OSError as error:
            raise _unreadable(self._path, error) from None


_KINDS = {
    stat.S_ISDIR: "a folder",
    stat.S_ISFIFO: "a FIFO (named pipe)",
    stat.S_ISCHR: "a character device",
    stat.S_ISBLK: "a block device",
    stat.S_ISSOCK: "a socket",
}


def open_model(path: str | Path) -> typing.BinaryIO:
    """A model file opened for reading, refused unless it is a regular file.

    Opened non-blocking and checked on the open descriptor: a FIFO would block ``open`` until a
    writer comes and a device such as ``/dev/zero`` never ends, so either would hang the reader.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise ModelFileError(f"model file {path} does not exist") from None
    except OSError as error:
        raise _unreadable(path, error) from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((name for test, name in _KINDS.items() if test(mode)), "of an unknown kind")
        raise ModelFileError(f"model file {path} is {kind}, not a regular file: refusing to read it")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def _unreadable(path: str | Path, error: OSError) -> ModelFileError:
    """The system refusing to open or read a model file (permission denied, an I/O error), in its words."""
    return ModelFileError(f"model file {path} cannot be read: {error.strerror or error}")


def arrays_checksum(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over every array's name, dtype, shape and bytes, in name order; checks ``cancel``
    between blocks of at most 1 MiB."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{array.dtype.str}|{array.shape}|".encode())
        data = array.reshape(-1).view(np.uint8) if array.nbytes else b""  # its bytes, as tobytes() but no copy
        for start in range(0, len(data), BLOCK):
            cancel.check(READ)
            digest.update(data[start : start + BLOCK])
    return digest.hexdigest()


def header_checksum(header: dict) -> str:
    """SHA-256 of the header's canonical JSON without its own ``header_checksum`` field (version 2)."""
    fields = {key: value for key, value in header.items() if key != HEADER_CHECKSUM}
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


def _arrays_of(db: HierarchicalDatabase) -> dict[str, np.ndarray]:
    arrays = {
        "human": db.human,
        "robot": db.robot,
        "offsets": db.offsets.astype(np.int64),
        "scaler_mean": db.scaler.mean,
        "scaler_scale": db.scaler.scale,
    }
    for number, level in enumerate(db.levels, start=1):
        arrays[f"level{number}_labels"] = level.labels.astype(np.int64)
        arrays[f"level{number}_parent"] = level.parent.astype(np.int64)
        arrays[f"level{number}_is_leaf"] = level.is_leaf.astype(bool)
    return arrays


def save(db: HierarchicalDatabase, path: str | Path) -> Path:
    """Write ``db`` to ``path`` atomically; the previous file stays intact if anything fails."""
    path = Path(path)
    arrays = _arrays_of(db)
    header = {
        "format": FORMAT,
        "version": VERSION,
        "parameters": db.parameters(),
        "human_axes": list(db.human_axes),
        "joint_names": list(db.joint_names),
        "demo_names": list(db.demo_names),
        "demo_tasks": list(db.demo_tasks),
        "t_D": db.period,
        "levels": db.depth,
        "sources": db.sources,
        "human_frame": db.human_frame,
        "checksum": arrays_checksum(arrays),
    }
    header[HEADER_CHECKSUM] = header_checksum(header)
    header_bytes = np.frombuffer(json.dumps(header, sort_keys=True).encode(), dtype=np.uint8)
    if not path.parent.is_dir():
        raise ModelFileError(f"cannot write model {path}: folder {path.parent} does not exist")
    write_atomically(path, lambda handle: np.savez(handle, **{HEADER: header_bytes}, **arrays))
    return path


def read_header(path: str | Path) -> dict:
    """The JSON header of a model file, checked for format and version."""
    return _read(Path(path))[0]


def _read(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    with open_model(path) as handle:
        return _read_open(path, _CancellableReader(path, handle))


def _read_open(path: Path, handle: typing.BinaryIO) -> tuple[dict, dict[str, np.ndarray]]:
    magic = handle.read(6)
    handle.seek(0)
    if not magic:
        raise ModelFileError(f"model file {path} is empty")
    if magic[:1] == b"\x80" and 2 <= magic[1] <= 5:  # a pickle's protocol opcode
        raise ModelFileError(
            f"model file {path} holds pickled data; model files never contain pickles, refusing to load it"
        )
    if magic == b"\x93NUMPY":
        raise ModelFileError(f"model file {path} is a bare .npy array, not an .npz model")
    if magic[:2] != b"PK":
        raise ModelFileError(f"model file {path} is not an hdb_collab model: not an .npz archive (starts {magic!r})")
    arrays: dict[str, np.ndarray] = {}
    try:
        with np.load(handle, allow_pickle=False) as npz:
            for name in npz.files:
                try:
                    arrays[name] = npz[name]
                except ValueError as error:
                    if "allow_pickle" in str(error):
                        raise ModelFileError(
                            f"model file {path}: array {name!r} holds pickled Python objects; "
                            "model files never contain pickles, refusing to load it"
                        ) from None
                    raise
    except (ModelFileError, cancel.Cancelled):
        raise
    except Exception as error:  # noqa: BLE001 - decoding damaged bytes fails in many ways (zip, npy header, zlib)
        if "pickle" in str(error):
            raise ModelFileError(
                f"model file {path} holds pickled data; model files never contain pickles, refusing to load it"
            ) from None
        raise ModelFileError(f"model file {path} is truncated or corrupt ({type(error).__name__}: {error})") from None
    if HEADER not in arrays:
        raise ModelFileError(f"model file {path} has no {HEADER!r} entry: not an hdb_collab model")
    try:
        header = json.loads(arrays.pop(HEADER).astype(np.uint8).tobytes().decode())
    except (ValueError, TypeError, UnicodeDecodeError, RecursionError) as error:
        raise ModelFileError(f"model file {path}: header is not valid JSON ({error})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ModelFileError(f"model file {path}: header format is not {FORMAT!r}")
    version = header.get("version")
    if not isinstance(version, int) or version < 1:
        raise ModelFileError(f"model file {path}: header version {version!r} is not a positive integer")
    if version > VERSION:
        raise ModelFileError(
            f"model file {path} has format version {version}, newer than this hdb_collab reads "
            f"(up to {VERSION}); upgrade hdb_collab or rebuild the model"
        )
    if version >= 2:
        if not isinstance(header.get(HEADER_CHECKSUM), str):
            raise ModelFileError(f"model file {path}: version {version} header lacks {HEADER_CHECKSUM!r}")
        if header_checksum(header) != header[HEADER_CHECKSUM]:
            raise ModelFileError(
                f"model file {path}: header checksum mismatch, the header is not the one saved (corrupted or tampered)"
            )
    return header, arrays


def load(path: str | Path) -> HierarchicalDatabase:
    """Read and fully check a model file; any defect raises ModelFileError naming it.

    Checks ``cancel`` between blocks read and hashed: inside ``cancel.cancellable(stop)`` it raises
    ``Cancelled`` once ``stop()`` is true and returns nothing, so a load stopped half-way never
    yields a model (nor a ``ModelFileError``: the file is not at fault).
    """
    from hdb_collab.core.database import DatabaseConfig, HierarchicalDatabase, Scaler

    path = Path(path)
    header, arrays = _read(path)
    fields = ("parameters", "human_axes", "joint_names", "demo_names", "t_D", "levels", "sources", "checksum")
    if header["version"] >= 2:
        fields += ("human_frame",)
    missing = [field for field in fields if field not in header]
    if missing:
        raise ModelFileError(f"model file {path}: header lacks {missing}")
    frame = header.get("human_frame", "")
    if not isinstance(frame, str):
        raise ModelFileError(f"model file {path}: header 'human_frame' must be a string, got {frame!r}")
    for field in ("human_axes", "joint_names", "demo_names"):
        if not isinstance(header[field], list) or not all(isinstance(name, str) for name in header[field]):
            raise ModelFileError(f"model file {path}: header {field!r} must be a list of strings")
        repeated = None if field == "demo_names" else first_repeated(header[field])  # two tasks' bags may share names
        if repeated is not None:
            raise ModelFileError(f"model file {path}: header {field!r} names {repeated!r} more than once")
    if not isinstance(header["sources"], dict) or not isinstance(header["parameters"], dict):
        raise ModelFileError(f"model file {path}: header 'sources' and 'parameters' must be objects")
    _check_parameters(path, header["parameters"], DatabaseConfig)
    n_levels = header["levels"]
    if isinstance(n_levels, bool) or not isinstance(n_levels, int) or n_levels < 1 or n_levels > len(arrays):
        raise ModelFileError(
            f"model file {path}: header 'levels' must be a positive integer, at most the {len(arrays)} arrays "
            f"stored, got {n_levels!r}"
        )
    expected = {"human", "robot", "offsets", "scaler_mean", "scaler_scale"}
    for number in range(1, n_levels + 1):
        expected |= {f"level{number}_labels", f"level{number}_parent", f"level{number}_is_leaf"}
    if absent := sorted(expected - arrays.keys()):
        raise ModelFileError(f"model file {path}: missing array(s) {absent}")
    if extra := sorted(arrays.keys() - expected):
        raise ModelFileError(f"model file {path}: unexpected array(s) {extra}")
    if arrays_checksum(arrays) != header["checksum"]:
        raise ModelFileError(
            f"model file {path}: checksum mismatch, the arrays are not the ones saved (corrupted or tampered)"
        )
    check = _Checker(path, arrays)
    axes, joints = list(header["human_axes"]), list(header["joint_names"])
    human = check.floats("human", (None, 2 * len(axes)))
    n = human.shape[0]
    robot = check.floats("robot", (n, 2 * len(joints)))
    offsets = check.ints("offsets", (len(header["demo_names"]) + 1,), 0, n)
    tasks = header.get("demo_tasks", [""] * len(header["demo_names"]))  # absent in files before tasks
    if (
        not isinstance(tasks, list)
        or len(tasks) != len(header["demo_names"])
        or not all(isinstance(t, str) for t in tasks)
    ):
        raise ModelFileError(f"model file {path}: header 'demo_tasks' must list one task name per demonstration")
    if offsets[0] != 0 or offsets[-1] != n or np.any(np.diff(offsets) < 2):
        raise ModelFileError(f"model file {path}: 'offsets' must rise from 0 to {n} by at least 2 per demonstration")
    scale = check.floats("scaler_scale", (human.shape[1],))
    if np.any(scale <= 0):
        raise ModelFileError(f"model file {path}: 'scaler_scale' must be positive")
    t_d = header["t_D"]
    if isinstance(t_d, bool) or not isinstance(t_d, (int, float)) or not np.isfinite(t_d) or t_d <= 0:
        raise ModelFileError(f"model file {path}: header 't_D' must be a positive number, got {t_d!r}")
    labels, parents, leaves = [], [], []
    previous_size = 1
    for number in range(1, n_levels + 1):
        parent = check.ints(f"level{number}_parent", (None,), -1 if number == 1 else 0, previous_size - 1)
        if number == 1 and parent.tolist() != [-1]:
            raise ModelFileError(f"model file {path}: level 1 must be one root node with parent -1")
        if np.any(np.diff(parent) < 0):
            raise ModelFileError(f"model file {path}: 'level{number}_parent' must be sorted by parent")
        labels.append(check.ints(f"level{number}_labels", (n,), 0, parent.shape[0] - 1))
        leaf = arrays[f"level{number}_is_leaf"]
        if leaf.dtype != bool or leaf.shape != parent.shape:
            raise ModelFileError(f"model file {path}: 'level{number}_is_leaf' must be bool of shape {parent.shape}")
        if number > 1 and np.any(parent[labels[-1]] != labels[-2]):
            raise ModelFileError(
                f"model file {path}: 'level{number}_labels' do not nest under level {number - 1}'s nodes"
            )
        parents.append(parent)
        leaves.append(leaf)
        previous_size = parent.shape[0]
    try:
        config = DatabaseConfig(**header["parameters"])
        db = HierarchicalDatabase(config)
        db._set_state(
            human=human,
            robot=robot,
            offsets=offsets,
            demo_names=tuple(header["demo_names"]),
            demo_tasks=tuple(tasks),
            period=float(t_d),
            human_axes=tuple(axes),
            joint_names=tuple(joints),
            scaler=Scaler(check.floats("scaler_mean", (human.shape[1],)), scale),
            labels_per_level=labels,
            parents=parents,
            leaves=leaves,
            sources=dict(header["sources"]),
            human_frame=frame,
        )
    except (TypeError, ValueError) as error:
        raise ModelFileError(f"model file {path}: inconsistent contents ({error})") from None
    return db


def _check_parameters(path: Path, parameters: dict, config: type) -> None:
    """Every header parameter a field of ``config`` with a value of its type (an int for a float too)."""
    hints = typing.get_type_hints(config)
    for key, value in parameters.items():
        kind = hints.get(key)
        if kind is None:
            raise ModelFileError(f"model file {path}: header parameter {key!r} is not one of {', '.join(hints)}")
        if isinstance(value, bool) or not isinstance(value, int if kind is int else (int, float)):
            raise ModelFileError(f"model file {path}: header parameter {key!r} must be {kind.__name__}, got {value!r}")


class _Checker:
    """Dtype, shape, range and finiteness checks with messages naming the file and array."""

    def __init__(self, path: Path, arrays: dict[str, np.ndarray]) -> None:
        self.path, self.arrays = path, arrays

    def _shaped(self, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
        array = self.arrays[name]
        if array.ndim != len(shape) or any(e is not None and e != a for e, a in zip(shape, array.shape, strict=True)):
            want = "(" + ", ".join("N" if e is None else str(e) for e in shape) + ")"
            raise ModelFileError(f"model file {self.path}: array {name!r} has shape {array.shape}, expected {want}")
        return array

    def floats(self, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
        array = self._shaped(name, shape)
        if array.dtype.kind != "f":
            raise ModelFileError(f"model file {self.path}: array {name!r} has dtype {array.dtype}, expected float")
        if not np.all(np.isfinite(array)):
            raise ModelFileError(f"model file {self.path}: array {name!r} contains NaN or infinite values")
        return array.astype(float, copy=False)

    def ints(self, name: str, shape: tuple[int | None, ...], low: int, high: int) -> np.ndarray:
        array = self._shaped(name, shape)
        if array.dtype.kind not in "iu":
            raise ModelFileError(f"model file {self.path}: array {name!r} has dtype {array.dtype}, expected integer")
        if array.size and (array.min() < low or array.max() > high):
            raise ModelFileError(f"model file {self.path}: array {name!r} has values outside [{low}, {high}]")
        return array.astype(np.int64, copy=False)
