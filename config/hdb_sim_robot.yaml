# Every parameter of hdb_sim_robot with its default (ros2 run hdb_collab hdb_sim_robot --ros-args --params-file ...).
/**/hdb_sim_robot:
  ros__parameters:
    # while the node runs, every CPU wakes within this many microseconds (0: polling idle; needs root); -1: the system's setting
    cpu_dma_latency: -1
    # start positions; one value: for every joint
    initial_positions: [0.0]
    # the robot's joints
    joint_names: ["joint_1", "joint_2"]
    # joint_states per second
    rate: 100.0
    # SCHED_FIFO priority of all the node's threads (1-99; needs CAP_SYS_NICE); 0: normal scheduling
    realtime_priority: 0
