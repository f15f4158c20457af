# Defaults of recorder_node (auv_msgs_py.recorder.RecorderNode); load with `--ros-args --params-file`.
# Every entry is declared with a description (see `ros2 param describe /recorder_node topics`).
recorder_node:
  ros__parameters:
    use_sim_time: false     # true: stamp messages with /clock time (the sim's) instead of wall time
    topics: [all]           # 'all' = every contract topic (auv_msgs_py.topics) and /clock;
                            # relative names resolve in the node's namespace;
                            # 'name=pkg/msg/Type' records a topic outside the contract with that
                            # type (else its type is discovered from its publishers)
    output: ''              # bag folder to create; '' = ./bag_<UTC date>_<time>
    storage: mcap           # mcap | sqlite3
    flush_period: 1.0       # wall seconds between flushes: at most this much is lost on SIGKILL
