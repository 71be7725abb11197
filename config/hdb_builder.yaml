# Every parameter of hdb_builder with its default (ros2 run hdb_collab hdb_builder --ros-args --params-file ...).
/**/hdb_builder:
  ros__parameters:
    # seconds to wait for subscribers to get it
    announce_timeout: 5.0
    # bag folders, folders of bag folders (one a task), or folders of those
    demonstrations: [""]
    # pose position axes used, among x, y, z
    human_axes: ["x", "y"]
    # geometry_msgs/PoseStamped of the human
    human_topic: "/human/pose"
    # joints (empty: the bag's)
    joint_names: [""]
    # stay up after announcing (for late joiners)
    keep_alive: false
    # k-means initialisations per split
    kmeans_restarts: 3
    # deepest level of the tree
    max_levels: 7
    # seconds; refuse a bag whose poses or joint states pause longer (0: 10 x the stream's median interval, 0.15 s at least)
    max_stream_gap: 0.0
    # refuse a bag whose robot misses more of the poses' span
    max_uncovered_share: 0.1
    # a node with fewer samples is a leaf
    min_node_size: 200
    # refuse a bag shorter than this x the median
    min_relative_duration: 0.25
    # model file to write
    output: "model.hdb"
    # sensor_msgs/JointState of the robot
    robot_topic: "/joint_states"
    # seconds (0: median human interval)
    sample_period: 0.0
    # refuse to build if any bag is bad (else build from the good)
    strict: false
    # k-means seed (builds are deterministic)
    seed: 0
    # leaf below this x root variability
    variability_threshold: 0.15
