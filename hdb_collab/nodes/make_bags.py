"""hdb_make_bags: demonstration bags of a LASA pair or a handover family, in the layout hdb_builder reads.

One bag per demonstration, ``OUT/<folder>/demo_<i>/`` (``i`` zero-padded: name order is demo
order): the human on /human/pose (geometry_msgs/PoseStamped: x and y of a LASA pair, x, y and z
of a handover) and the robot on /joint_states (sensor_msgs/JointState, positions and
velocities), both at the same stamps, one every t_D. Folders: ``H_R`` for ``H:R``,
``H_R_coupled`` for ``H:R@coupled``, ``handover/<family>`` for ``handover:<family>``
(``handover:all``: every family), where ``handover.json`` holds each demonstration's handover
point and timing.

A folder's bags are written in a hidden folder beside it and renamed into place once all are
complete (``--force``: the old folder replaced only then), so a failure, SIGINT or SIGTERM (exit
130 or 143) leaves the old folder as it was and no half-written one.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hdb_collab.bags import MAX_STAMP_NS, BagError, put_in_place, staging_folder, write_demonstration_bag
from hdb_collab.core import Demonstration, DemonstrationError
from hdb_collab.core.atomic import unwritable, write_text_atomically
from hdb_collab.core.stop_signals import Interrupted, stop_on_signals
from hdb_collab.datasets import TIMINGS, load_pair
from hdb_collab.datasets import handover as ho
from hdb_collab.nodes.common import tool_arguments

NS = 1_000_000_000
MANIFEST = "handover.json"
DEMO_SPACING = 100  # seconds from one demonstration's first stamp to the next one's

BagSets = Sequence[tuple[str, Sequence[Demonstration]]]  # (spec, its demonstrations) per bag folder


def bag_folder(spec: str) -> Path:
    """The folder, relative to ``--out``, of a spec's bags."""
    if spec.startswith(ho.PREFIX):
        return Path("handover", spec[len(ho.PREFIX) :])
    return Path(spec.replace(":", "_").replace("@", "_"))


def folder_specs(pair: str) -> list[str]:
    """The specs of the bag folders a spec writes: ``handover:all`` one per family, any other itself."""
    return [ho.PREFIX + family.name for family in ho.FAMILIES] if pair == ho.PREFIX + ho.ALL else [pair]


def span_ns(demos: Sequence[Demonstration]) -> int:
    """Nanoseconds from the first stamp of the bags of ``demos`` to their last (``write_demonstration_bag``'s)."""
    return max(DEMO_SPACING * i * NS + int(np.round((len(d) - 1) * d.period * NS)) for i, d in enumerate(demos))


def latest_start(sets: BagSets) -> int:
    """The latest ``start`` (s) whose bags of every set still fit a message header's stamp."""
    return (MAX_STAMP_NS - max(span_ns(demos) for _, demos in sets)) // NS


def check_start(start: int, sets: BagSets) -> None:
    """``StartError`` unless every stamp of the bags of ``sets`` from ``start`` (s) fits a bag: from
    the epoch to the last second of a header stamp's int32 (the MCAP log time's uint64 holds more)."""
    latest = latest_start(sets)
    if not 0 <= start <= latest:
        raise StartError(
            f"{start}: the stamps must fit a message header (int32 seconds since the epoch), so the first"
            f" must be from 0 to {latest} for these bags ({max(span_ns(d) for _, d in sets) / NS:.1f} s of stamps)"
        )


class StartError(ValueError):
    """A ``--start`` whose stamps the bags cannot hold: a usage error."""


def make_bags(
    pairs: str | Sequence[str], out: Path, timing: str = "recorded", start: int = 1_700_000_000, force: bool = False
) -> list[Path]:
    """Write the specs' bags under ``out``; demo i starts at ``start + 100 i`` seconds (epoch).

    Everything is checked before a bag is written: no folder in the way (unless ``force``), every
    demonstration loaded, every stamp within a header's range (``StartError``)."""
    specs = [spec for pair in ([pairs] if isinstance(pairs, str) else pairs) for spec in folder_specs(pair)]
    for spec in specs:
        check_absent(out, spec, force)
    sets = [(spec, load_pair(spec, timing)) for spec in specs]
    check_start(start, sets)
    return [write_bags(spec, demos, out, timing, start, force) for spec, demos in sets]


def check_absent(out: Path, spec: str, force: bool) -> None:
    """``BagError`` if the spec's folder exists and is not to be replaced."""
    folder = out / bag_folder(spec)
    if not force and (folder.exists() or folder.is_symlink()):
        raise BagError(f"{folder} exists; pass --force to replace it")


def write_bags(
    spec: str, demos: Sequence[Demonstration], out: Path, timing: str, start: int, force: bool = False
) -> Path:
    """The bags of ``demos`` (and a handover spec's manifest) in a folder beside the spec's, renamed
    to it once complete (``force``: replacing the old one then); a failure or an interrupt removes
    them and leaves an old folder as it was."""
    folder = out / bag_folder(spec)
    names = [f"demo_{i:0{len(str(len(demos) - 1))}d}" for i in range(len(demos))]  # name order is demo order
    with staging_folder(folder) as stage:
        staged = stage / folder.name
        staged.mkdir()
        for i, (name, demo) in enumerate(zip(names, demos, strict=True)):
            write_demonstration_bag(staged / name, demo, (start + DEMO_SPACING * i) * NS)
        if spec.startswith(ho.PREFIX):
            write_text_atomically(staged / MANIFEST, _manifest(names, demos, timing))
        put_in_place(staged, folder, replace=force)
    return folder


def _manifest(names: Sequence[str], demos: Sequence[Demonstration], timing: str) -> str:
    made = {d.demonstration.name: d for d in ho.generated()}
    return (
        json.dumps(
            {
                "seed": ho.DEFAULT_SEED,
                "timing": timing,
                "demos": [
                    {
                        "bag": name,
                        "name": demo.name,
                        "handover_point": made[demo.name].handover_point.tolist(),
                        "hand_start": made[demo.name].hand_start,
                        "hand_arrival": made[demo.name].hand_arrival,
                        "robot_arrival": made[demo.name].robot_arrival,
                    }
                    for name, demo in zip(names, demos, strict=True)
                ],
            },
            indent=1,
        )
        + "\n"
    )


def out_problem(out: Path) -> str | None:
    """Why bag folders cannot be made under ``out`` (it, or the nearest existing folder above it,
    is a file or takes no new file), or ``None``; nothing is created."""
    existing = next(p for p in (out, *out.parents) if p.exists() or p.is_symlink())
    return unwritable(existing)


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hdb_make_bags", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--pair", action="append", help="H:R, H:R@coupled or handover:FAMILY|all (repeatable; default GShape:JShape)"
    )
    parser.add_argument("--out", type=Path, default=Path("bags"))
    parser.add_argument("--timing", choices=TIMINGS, default="recorded")
    parser.add_argument("--start", type=int, default=1_700_000_000, help="first stamp, seconds since the epoch")
    parser.add_argument("--force", action="store_true", help="replace existing bags (once the new ones are complete)")
    options = parser.parse_args(tool_arguments(parser, sys.argv if args is None else args))
    if options.start < 0:
        parser.error(f"--start {options.start}: the stamps must fit a message header, seconds since the epoch")
    given = (options.out, options.timing, options.start, options.force)
    if (problem := out_problem(options.out)) is not None:
        print(f"hdb_make_bags: --out {options.out}: {problem}", file=sys.stderr)
        return 1
    with stop_on_signals() as requested:
        try:
            with requested.raising(Interrupted):  # a bag half-written is removed on the way out
                folders = make_bags(options.pair or ["GShape:JShape"], *given)
        except StartError as error:
            parser.error(f"--start {error}")
        except (BagError, DemonstrationError) as error:
            print(f"hdb_make_bags: {error}", file=sys.stderr)
            return 1
        except OSError as error:
            print(f"hdb_make_bags: cannot write the bags under {options.out}: {error}", file=sys.stderr)
            return 1
        except Interrupted as stop:
            print(
                f"hdb_make_bags: interrupted by {stop.name}: the bags being written were removed, older ones left",
                file=sys.stderr,
            )
            return stop.exit_code
    for folder in folders:
        print(f"{sum(1 for p in folder.iterdir() if p.is_dir())} bags in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
