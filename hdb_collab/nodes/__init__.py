"""ROS 2 nodes: thin rclpy wrappers around the ROS-free core, bags and live layer.

One node a module; each module has ``main(args=None)`` (a console script, and ``python -m``).
"""
