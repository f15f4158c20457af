# Defaults of sim_node (auv_sim.node.SimNode); load with `--ros-args --params-file`.
# Every entry is declared with a description and range (see `ros2 param describe`).
sim_node:
  ros__parameters:
    use_sim_time: true          # the sim publishes /clock and follows it like every node
    dt: 0.01                    # plant step [s]
    steps_per_command: 5        # plant steps per odometry message / command: control_dt 0.05 s (controller_node.yaml dt)
    clock_start: 1.0            # first stamp [s]; time 0 means "no clock yet" to rclpy
    duration: 0.0               # simulated seconds to run; 0 = until stopped
    lockstep: true              # step only when the wrench stamped for the step has arrived
    lockstep_timeout: 1.0       # wall s to wait for a step's wrench once commands flow (0 = forever)
    startup_timeout: 0.0        # wall s to wait for the first wrench (0 = forever)
    resend_period: 0.05         # wall s between resends of the current odometry while waiting
    real_time_factor: 0.0       # 0 = as fast as the CPU allows; 1 = real time
    vehicle_file: ''            # '' = auv_sim/config/remus100.yaml (the shared vehicle description)
    actuation: underactuated    # underactuated (X, M, N) | full (all six)
    disturbances: paper         # preset (paper | none) or a disturbance YAML file
    seed: 0
    initial_position: [0.0, 0.0, 0.0]     # NED [m]
    initial_rpy: [0.0, 0.0, 0.0]          # roll, pitch, yaw [rad]
    initial_nu: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    world_frame: map_ned
    body_frame: base_link_frd
    publish_clock: true
    clock_period: 0.0           # [s] of sim time between /clock messages; 0 = with every odometry
    diagnostics_period: 1.0     # [s] of node (simulated) time
    wait_log_period: 3.0        # wall s: while waiting, log what is awaited at most this often
    paused: false               # hold at the current step (the mission releases it once its recorder is ready)
    keep_history: true          # the run history: bounded (history_length in memory, or streamed to log_file)
    history_length: 60.0        # [s] of simulated history kept in memory without log_file (~340 B per plant step)
    log_file: ''                # .npz of the run history, written at the end ('' = off)
    exit_at_end: true           # the process exits once a run with a duration has ended (said on sim/end)
