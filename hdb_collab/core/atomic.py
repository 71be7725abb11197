"""Writing a file atomically: a reader finds the old file or the new one, never half of one.

The bytes go to a temporary file in the same folder, flushed and synced, which is then renamed
over the target. A temporary file is private (mode 0600), and renamed as it is it left every model
unreadable to a node running as another user or in another container: it is given the target's
mode, or for a new file what the umask leaves of 0666, as ``open`` would have.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import BinaryIO


def write_atomically(path: Path, write: Callable[[BinaryIO], None]) -> None:
    """Call ``write`` on a temporary file beside ``path``, then put it in place; nothing is left
    behind if anything fails, and the previous file stays intact."""
    handle = tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp", delete=False)
    try:
        with handle:
            write(handle)
            handle.flush()
            os.fchmod(handle.fileno(), _mode_for(path))
            os.fsync(handle.fileno())
        os.replace(handle.name, path)
    except BaseException:
        Path(handle.name).unlink(missing_ok=True)
        raise
    _sync_folder(path.parent)


def write_text_atomically(path: Path, text: str) -> Path:
    """``text`` (UTF-8) into ``path`` atomically (``write_atomically``); returns ``path``."""
    write_atomically(path, lambda handle: handle.write(text.encode()))
    return path


def unwritable(folder: Path) -> str | None:
    """Why no file can be written in ``folder``, or None: it, or one on the way to it, is not a
    folder, it does not exist, or it takes no new file (tried as ``write_atomically`` writes: a named
    temporary file made there and removed). Every command that writes checks its output so before
    its work, not after it."""
    folder = Path(folder)
    try:
        existing = next(p for p in (folder, *folder.parents) if p.exists())  # the root exists
        if not existing.is_dir():
            return f"{existing} is {'a file' if existing.is_file() else 'no folder'}, not a folder"
        if existing != folder:
            return f"folder {folder} does not exist"
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe.", suffix=".tmp"):
            pass
    except OSError as error:  # one on the way that may not be looked into, or the file refused
        return f"folder {folder} takes no new file ({error.strerror or error})"
    return None


def made_folder(folder: Path) -> list[Path]:
    """Make ``folder`` (and those above it) and check a file can be written in it: ``ValueError``
    saying why not (``unwritable``), nothing made left behind. Returns the folders made, deepest
    first, for ``remove_empty`` once nothing was written after all."""
    folder = Path(folder)
    made = [f for f in (folder, *folder.parents) if not f.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        pass  # ``unwritable`` says why
    if (problem := unwritable(folder)) is not None:
        remove_empty(made)
        raise ValueError(problem)
    return made


def remove_empty(folders: Sequence[Path]) -> None:
    """Take away those of ``folders`` (deepest first) that are empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            pass


def _mode_for(path: Path) -> int:
    """The permission bits ``path`` has, or a new file made with ``open`` would get."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        return 0o666 & ~_umask()


def _umask() -> int:
    """The process's umask, read without changing it where Linux says it (threads may be creating
    files meanwhile); else set and restored at once."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    umask = os.umask(0o022)
    os.umask(umask)
    return umask


def _sync_folder(folder: Path) -> None:
    """Make the rename durable (POSIX); harmless where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
