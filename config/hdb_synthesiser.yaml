# Every parameter of hdb_synthesiser with its default (ros2 run hdb_collab hdb_synthesiser --ros-args --params-file ...).
/**/hdb_synthesiser:
  ros__parameters:
    # while the node runs, every CPU wakes within this many microseconds (0: polling idle; needs root); -1: the system's setting
    cpu_dma_latency: -1
    # seconds between /diagnostics messages
    diagnostics_period: 1.0
    # joints the limits apply to; * = any other
    limit_joint_names: ["*"]
    # a trajectory outside the limits: clamp (slow down, clip) or refuse
    limit_mode: "clamp"
    # longest time (s) the joint state is moved on to now
    max_extrapolation: 0.1
    # seconds after which a joint state is stale: no trajectory
    max_joint_state_age: 0.5
    # seconds a path's stamp may be from now (before or after); further: refused
    max_path_age: 1.0
    # seconds from a path's stamp to its end; longer: refused as malformed
    max_path_duration: 60.0
    # largest allowed jump of the first point from the joints, per joint
    max_start_step: 0.1
    # speed limit per limit joint
    max_velocity: [.inf]
    # at most one trajectory per this many seconds (0: one per path)
    min_publish_period: 0.0
    # seconds between trajectory points
    output_period: 0.05
    # upper position bound per limit joint
    position_max: [.inf]
    # lower position bound per limit joint
    position_min: [-.inf]
    # SCHED_FIFO priority of all the node's threads (1-99; needs CAP_SYS_NICE); 0: normal scheduling
    realtime_priority: 0
    # start the DMP at the robot's velocity
    use_joint_velocities: true
