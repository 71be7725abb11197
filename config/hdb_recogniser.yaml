# Every parameter of hdb_recogniser with its default (ros2 run hdb_collab hdb_recogniser --ros-args --params-file ...).
/**/hdb_recogniser:
  ros__parameters:
    # while the node runs, every CPU wakes within this many microseconds (0: polling idle; needs root); -1: the system's setting
    cpu_dma_latency: -1
    # keep nodes in sequences costing at most best + cut_off
    cut_off: 2.0
    # seconds between /diagnostics messages
    diagnostics_period: 1.0
    # frame the poses must be in (empty: the model's frame)
    frame_id: ""
    # seconds of the hold path sent on low confidence
    hold_duration: 0.5
    # on low confidence: hold (send a stop path once) or none
    low_confidence_action: "hold"
    # recognition cost above which no path is sent, in units of the demos' own (0: off)
    max_cost: 3.0
    # seconds: poses further apart (or jumping back further) restart the window; at least the model's period
    max_pose_gap: 0.15
    # registered method: hdb, or any other fitted on the model's demos
    method: "hdb"
    # the method's hyper-parameters as field=value, e.g. blend_tasks=1 (hdb: none)
    method_options: [""]
    # model file (.hdb) to load; empty: wait for hdb/model
    model_path: ""
    # poses queued by the middleware (best effort)
    pose_queue_depth: 200
    # SCHED_FIFO priority of all the node's threads (1-99; needs CAP_SYS_NICE); 0: normal scheduling
    realtime_priority: 0
    # the robot's joints (empty: those on joint_states)
    robot_joint_names: [""]
    # dp (dynamic programming) or exhaustive
    solver: "dp"
    # first tree level searched (1 = root)
    start_level: 3
    # announce a new task on hdb/task once this confident (0: at once)
    task_min_confidence: 0.9
    # lambda: weight of -log P(transition)
    transition_weight: 1.0
    # sliding window length n_W, in database periods
    window: 4
