"""The executables' start: each imports its module inside a guard, so a Ctrl-C during the imports
(numpy, scikit-learn and rclpy take a second or two) ends it with one line and exit 130, not a
``KeyboardInterrupt`` traceback through whichever import it hit. What runs after is the module's
own ``main``, which handles signals itself."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from functools import partial


def run(name: str, module: str) -> int:
    """Import ``module`` and return its ``main()``; exit 130 if interrupted while importing."""
    try:
        main: Callable[[], int] = importlib.import_module(module).main
    except KeyboardInterrupt:
        print(f"{name}: interrupted while starting", file=sys.stderr)
        return 130
    return main()


hdb_builder = partial(run, "hdb_builder", "hdb_collab.nodes.builder")
hdb_recogniser = partial(run, "hdb_recogniser", "hdb_collab.nodes.recogniser")
hdb_synthesiser = partial(run, "hdb_synthesiser", "hdb_collab.nodes.synthesiser")
hdb_replay = partial(run, "hdb_replay", "hdb_collab.nodes.replay")
hdb_record = partial(run, "hdb_record", "hdb_collab.nodes.record")
hdb_sim_robot = partial(run, "hdb_sim_robot", "hdb_collab.nodes.sim_robot")
hdb_make_bags = partial(run, "hdb_make_bags", "hdb_collab.nodes.make_bags")
hdb_evaluate = partial(run, "hdb_evaluate", "hdb_collab.evaluation.cli")


def main(argv: list[str] | None = None) -> int:
    """``python -m hdb_collab.entry MODULE [ARG ...]``: ``python -m MODULE [ARG ...]`` with its imports
    guarded, for what has no executable (``make demo`` runs ``hdb_collab.demo`` so)."""
    module, *args = sys.argv[1:] if argv is None else argv
    sys.argv = [module, *args]
    return run(f"python -m {module}", module)


if __name__ == "__main__":
    sys.exit(main())
