"""hdb_make_bags: demonstration bags of a LASA pair, in the layout hdb_builder reads.

One bag per demonstration, ``OUT/<H>_<R>/demo_<i>/``: the human on /human/pose
(geometry_msgs/PoseStamped, x and y) and the robot on /joint_states (sensor_msgs/JointState,
joint_1 and joint_2, positions and velocities), both at the same stamps, one every t_D.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from rclpy.utilities import remove_ros_args

from hdb_collab.bags import BagError, write_demonstration_bag
from hdb_collab.core import DemonstrationError
from hdb_collab.datasets import TIMINGS, load_pair

NS = 1_000_000_000


def make_bags(pair: str, out: Path, timing: str = "recorded", start: int = 1_700_000_000, force: bool = False) -> Path:
    """Write the pair's bags under ``out``; demo i starts at ``start + 100 i`` seconds (epoch)."""
    demos = load_pair(pair, timing)
    folder = out / pair.replace(":", "_")
    if folder.exists():
        if not force:
            raise BagError(f"{folder} exists; pass --force to replace it")
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for i, demo in enumerate(demos):
        write_demonstration_bag(folder / f"demo_{i}", demo, (start + 100 * i) * NS)
    return folder


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hdb_make_bags", description=__doc__.splitlines()[0])
    parser.add_argument("--pair", action="append", help="LASA pair H:R (repeatable; default GShape:JShape)")
    parser.add_argument("--out", type=Path, default=Path("bags"))
    parser.add_argument("--timing", choices=TIMINGS, default="recorded")
    parser.add_argument("--start", type=int, default=1_700_000_000, help="first stamp, seconds since the epoch")
    parser.add_argument("--force", action="store_true", help="replace existing bags")
    options = parser.parse_args(remove_ros_args(sys.argv if args is None else args)[1:])
    try:
        for pair in options.pair or ["GShape:JShape"]:
            folder = make_bags(pair, options.out, options.timing, options.start, options.force)
            print(f"{pair}: {len(list(folder.iterdir()))} bags in {folder}")
    except (BagError, DemonstrationError) as error:
        print(f"hdb_make_bags: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
