"""hdb_collab: cooperative movements through hierarchical database search (Deniša et al. 2017).

The public API is the ROS-free core; importing it never imports rclpy.
"""

from hdb_collab.core import *  # noqa: F403
from hdb_collab.core import __all__  # noqa: F401
