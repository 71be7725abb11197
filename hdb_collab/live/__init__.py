"""The ROS-free live layer: message conversions, live recognition, planning, controller checks,
the trajectory follower, the offline closed loop, and running the pipeline as processes."""
