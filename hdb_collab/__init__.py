"""hdb_collab: cooperative movements through hierarchical database search (Deniša et al. 2017).

The public API is the ROS-free core (``from hdb_collab import HierarchicalDatabase``); importing it
never imports rclpy. The core is imported on first use, not with the package: the executables'
start-up (``hdb_collab.entry``) must be able to catch a Ctrl-C during the second its imports take.
"""

from __future__ import annotations

import importlib


def __getattr__(name: str) -> object:
    core = importlib.import_module("hdb_collab.core")
    if name == "__all__" or name in core.__all__:
        return getattr(core, name)
    raise AttributeError(f"module 'hdb_collab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *importlib.import_module("hdb_collab.core").__all__})
