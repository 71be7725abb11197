# Every parameter of hdb_recogniser with its default (ros2 run hdb_collab hdb_recogniser --ros-args --params-file ...).
hdb_recogniser:
  ros__parameters:
    # keep nodes in sequences costing at most best + cut_off
    cut_off: 2.0
    # a gap longer than this many periods restarts the window
    max_gap: 5.0
    # registered method: hdb, or any other fitted on the model's demos
    method: "hdb"
    # model file (.hdb) to load; empty: wait for hdb/model
    model_path: ""
    # poses queued while an update runs (best effort)
    pose_queue_depth: 200
    # dp (dynamic programming) or exhaustive
    solver: "dp"
    # first tree level searched (1 = root)
    start_level: 3
    # lambda: weight of -log P(transition)
    transition_weight: 1.0
    # sliding window length n_W, in database periods
    window: 4
