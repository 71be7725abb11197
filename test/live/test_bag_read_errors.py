"""A bag that cannot be read says why, in one line naming the bag and the file: every failure to open
or read an MCAP file or ``metadata.yaml`` was "truncated or corrupt", or rosbags' words (a YAML
error over eight lines, "Some database files are missing: [...]", "File ... seems to be empty.")."""

import builtins
import errno
import os
from pathlib import Path

import pytest

from hdb_collab import bags
from hdb_collab.bags import BagError
from test.conftest import synthetic_demos, write_damaged_crc_bag

START = 1_700_000_000 * 10**9
# What the builder reads a bag with, what hdb_replay reads it with (topics, then messages), and the
# CRC check: each must say the same.
READERS = (bags.read_demonstration, bags.read_topics, bags.read_messages)


@pytest.fixture
def bag(tmp_path) -> Path:
    """A good demonstration bag, ``bag/bag.mcap`` and its ``metadata.yaml``."""
    return bags.write_demonstration_bag(tmp_path / "bag", synthetic_demos(n_demos=1)[0], START)


def refusals(bag: Path, readers=READERS) -> dict[str, str]:
    """What each reader raised on ``bag``, by its name."""
    said = {}
    for read in readers:
        with pytest.raises(BagError) as raised:
            read(bag)
        said[read.__name__] = str(raised.value)
    return said


def refuse(monkeypatch, owner: object, name: str, matches, code: int = errno.EACCES) -> None:
    """``owner.name`` (``os.stat``, our ``open``, ...) raising the system's ``code`` for the paths that
    ``matches``, as it does for a user who may not (root reads anyway, so the refusal is injected)."""
    real = getattr(owner, name, None) or getattr(builtins, name)

    def refusing(path=".", *args, **kwargs):
        if isinstance(path, str | os.PathLike) and matches(Path(path)):
            raise OSError(code, os.strerror(code), str(path))  # PermissionError for EACCES
        return real(path, *args, **kwargs)

    monkeypatch.setattr(owner, name, refusing, raising=False)


def folder_for_mcap(bag: Path) -> None:
    (bag / "bag.mcap").unlink()
    (bag / "bag.mcap").mkdir()


def truncate(bag: Path) -> None:
    data = (bag / "bag.mcap").read_bytes()
    (bag / "bag.mcap").write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize(
    ("spoil", "reason"),
    [
        (folder_for_mcap, "bag.mcap is a folder, not a file"),
        (lambda bag: (bag / "bag.mcap").write_bytes(b""), "bag.mcap is empty"),
        (truncate, "MCAP file bag.mcap is truncated or corrupt (EndOfFile: the file ends in the middle of a record)"),
    ],
    ids=["a folder for the MCAP file", "an empty MCAP file", "a truncated MCAP file"],
)
def test_an_mcap_file_that_cannot_be_read_is_named_with_the_cause(bag, spoil, reason):
    """A folder there or an empty file was "truncated or corrupt (IsADirectoryError: ...)" or "(EndOfFile:
    ...)" to the builder; to hdb_replay "Could not open file ...: Is a directory." or "seems to be empty";
    a truncated file was "File end magic is invalid." to hdb_replay."""
    spoil(bag)
    said = refusals(bag, (*READERS, bags.check_mcap_crcs))
    assert said == dict.fromkeys(said, f"bag {bag}: {reason}")


@pytest.mark.parametrize(
    ("metadata", "reason"),
    [
        (
            "rosbag2_bagfile_information: [unclosed\n  : : {\n",
            "metadata.yaml is not YAML (expected ',' or ']', but got ':', line 2 column 3)",
        ),
        ("- a list\n- of words\n", "metadata.yaml is no rosbag2 metadata: it lists no files"),
        ("", "metadata.yaml is empty"),
    ],
    ids=["not YAML", "YAML of another shape", "empty"],
)
def test_metadata_that_cannot_be_read_is_named_with_the_cause_in_one_line(bag, metadata, reason):
    """Not YAML: rosbags' parser error over eight lines, after "cannot open bag"; YAML of another shape
    or none: "Invalid bag metadata: list indices must be integers or slices, not str."."""
    (bag / "metadata.yaml").write_text(metadata)
    for said in refusals(bag).values():
        assert said.startswith(f"bag {bag}: {reason}") and "\n" not in said, said


@pytest.mark.parametrize(
    ("move", "there"), [("other.mcap", "other.mcap"), (None, "no MCAP file")], ids=["renamed", "none at all"]
)
def test_a_listed_mcap_file_that_is_not_there_is_named_with_what_the_folder_has(bag, move, there):
    """Was "cannot open bag ...: Some database files are missing: ['/.../bag.mcap']"."""
    if move is None:
        (bag / "bag.mcap").unlink()
    else:
        (bag / "bag.mcap").rename(bag / move)
    said = refusals(bag)
    assert said == dict.fromkeys(
        said, f"bag {bag}: metadata.yaml lists bag.mcap, which does not exist (the folder has {there})"
    )


@pytest.fixture
def unreadable():
    """``unreadable(path)`` takes every permission off ``path`` (chmod 000), given back at the end;
    skips the test where that does not stop reading: as root (euid 0), who reads anyway."""
    made = []

    def take(path: Path) -> Path:
        made.append((path, path.stat().st_mode))
        path.chmod(0)
        if os.access(path, os.R_OK):
            pytest.skip(f"chmod 000 does not stop euid {os.geteuid()} reading (root reads anyway)")
        return path

    yield take
    for path, mode in reversed(made):
        path.chmod(mode)


@pytest.mark.parametrize("name", ["bag.mcap", "metadata.yaml"])
def test_a_file_the_user_may_not_read_is_named_as_such(bag, unreadable, name):
    """The MCAP file was "truncated or corrupt (PermissionError: ...)" to the builder, the metadata
    "cannot open bag ...: [Errno 13] Permission denied: '...'"."""
    unreadable(bag / name)
    readers = (*READERS, bags.check_mcap_crcs) if name.endswith(".mcap") else READERS
    said = refusals(bag, readers)
    assert said == dict.fromkeys(said, f"bag {bag}: cannot read {name}: permission denied")


@pytest.mark.parametrize("code", [errno.EACCES, errno.EIO])
def test_a_file_the_system_refuses_to_read_is_named_with_its_reason_also_as_root(bag, monkeypatch, code):
    """The permission tests above skip as root, who reads anyway: the system's refusal injected at
    our opener (which the builder's reading and the CRC check go through) is said in its words."""
    refuse(monkeypatch, bags, "open", lambda path: path == bag / "bag.mcap", code)
    said = refusals(bag, (bags.read_demonstration, bags.check_mcap_crcs))
    assert said == dict.fromkeys(said, f"bag {bag}: cannot read bag.mcap: {os.strerror(code).lower()}")


def test_a_bag_folder_the_user_may_not_look_into_is_a_bad_bag_not_a_traceback(bag, unreadable):
    """``find_bag_folders`` raised PermissionError (the builder ended on a traceback)."""
    unreadable(bag)
    found, bad = bags.find_bag_folders([bag])
    assert found == [] and bad == {str(bag): f"{bag}: cannot read {bag / 'metadata.yaml'}: permission denied"}
    assert bags.read_demonstration_bags([bag]).bad == bad


def test_reading_a_bag_folder_the_user_may_not_look_into_says_so_in_one_line(bag, unreadable):
    """``read_demonstration`` raised PermissionError (checking for ``metadata.yaml``), the others said why."""
    unreadable(bag)
    said = refusals(bag)
    assert said == dict.fromkeys(said, f"bag {bag}: cannot read metadata.yaml: permission denied")


def test_reading_a_bag_folder_the_system_refuses_to_look_into_says_so_also_as_root(bag, monkeypatch):
    """The test above skips as root, who reads anyway: a folder that may not be looked into, injected
    (whatever is in it refused, to look at or to open), is said as there."""
    for owner, name in ((os, "stat"), (bags, "open")):
        refuse(monkeypatch, owner, name, lambda path: path.parent == bag)
    said = refusals(bag)
    assert said == dict.fromkeys(said, f"bag {bag}: cannot read metadata.yaml: permission denied")


@pytest.fixture
def unlistable(monkeypatch):
    """``unlistable(folder)``: ``folder`` may be entered but not listed (chmod 111), injected, as root
    lists anyway."""

    def make(folder: Path) -> None:
        for name in ("scandir", "listdir"):
            refuse(monkeypatch, os, name, lambda path: path == folder)
        assert list(folder.glob("*.mcap")) == []  # as the folder's mode makes it

    return make


def test_a_bag_folder_that_may_be_entered_but_not_listed_names_its_files_as_sources(bag, unlistable):
    """rosbags reads the files ``metadata.yaml`` names; the model's source hashes took the files a glob
    found, none, so a model built from such a bag named no source."""
    unlistable(bag)
    read = bags.read_demonstration_bags([bag])
    assert read.bad == {} and list(read.sources) == [str(bag / "bag.mcap")]


def test_a_bag_folder_that_may_be_entered_but_not_listed_has_its_crcs_checked(tmp_path, unlistable):
    """The CRC check took the files a glob found, none there, so a damaged chunk went unchecked."""
    bag = write_damaged_crc_bag(tmp_path / "bag")
    unlistable(bag)
    with pytest.raises(BagError, match="data.mcap is truncated or corrupt"):
        bags.check_mcap_crcs(bag)
