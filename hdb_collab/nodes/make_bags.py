"""hdb_make_bags: demonstration bags of a LASA pair or a handover family, in the layout hdb_builder reads.

One bag per demonstration, ``OUT/<folder>/demo_<i>/`` (``i`` zero-padded: name order is demo
order): the human on /human/pose (geometry_msgs/PoseStamped: x and y of a LASA pair, x, y and z
of a handover) and the robot on /joint_states (sensor_msgs/JointState, positions and
velocities), both at the same stamps, one every t_D. Folders: ``H_R`` for ``H:R``,
``H_R_coupled`` for ``H:R@coupled``, ``handover/<family>`` for ``handover:<family>``
(``handover:all``: every family), where ``handover.json`` holds each demonstration's handover
point and timing.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from hdb_collab.bags import BagError, write_demonstration_bag
from hdb_collab.core import DemonstrationError
from hdb_collab.core.atomic import write_text_atomically
from hdb_collab.datasets import TIMINGS, load_pair
from hdb_collab.datasets import handover as ho
from hdb_collab.nodes.common import tool_arguments

NS = 1_000_000_000
MANIFEST = "handover.json"


def bag_folder(spec: str) -> Path:
    """The folder, relative to ``--out``, of a spec's bags."""
    if spec.startswith(ho.PREFIX):
        return Path("handover", spec[len(ho.PREFIX) :])
    return Path(spec.replace(":", "_").replace("@", "_"))


def make_bags(
    pair: str, out: Path, timing: str = "recorded", start: int = 1_700_000_000, force: bool = False
) -> list[Path]:
    """Write the spec's bags under ``out``; demo i starts at ``start + 100 i`` seconds (epoch)."""
    if pair == ho.PREFIX + ho.ALL:
        return [
            folder for family in ho.FAMILIES for folder in make_bags(ho.PREFIX + family.name, out, timing, start, force)
        ]
    demos = load_pair(pair, timing)
    folder = out / bag_folder(pair)
    if folder.exists():
        if not force:
            raise BagError(f"{folder} exists; pass --force to replace it")
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    names = [f"demo_{i:0{len(str(len(demos) - 1))}d}" for i in range(len(demos))]  # name order is demo order
    for i, (name, demo) in enumerate(zip(names, demos, strict=True)):
        write_demonstration_bag(folder / name, demo, (start + 100 * i) * NS)
    if pair.startswith(ho.PREFIX):
        made = {d.demonstration.name: d for d in ho.generated()}
        write_text_atomically(
            folder / MANIFEST,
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
            + "\n",
        )
    return [folder]


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hdb_make_bags", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--pair", action="append", help="H:R, H:R@coupled or handover:FAMILY|all (repeatable; default GShape:JShape)"
    )
    parser.add_argument("--out", type=Path, default=Path("bags"))
    parser.add_argument("--timing", choices=TIMINGS, default="recorded")
    parser.add_argument("--start", type=int, default=1_700_000_000, help="first stamp, seconds since the epoch")
    parser.add_argument("--force", action="store_true", help="replace existing bags")
    options = parser.parse_args(tool_arguments(parser, sys.argv if args is None else args))
    try:
        for pair in options.pair or ["GShape:JShape"]:
            for folder in make_bags(pair, options.out, options.timing, options.start, options.force):
                print(f"{pair}: {sum(1 for p in folder.iterdir() if p.is_dir())} bags in {folder}")
    except (BagError, DemonstrationError) as error:
        print(f"hdb_make_bags: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
