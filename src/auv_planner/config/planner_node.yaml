# Defaults of planner_node (auv_planner.node.PlannerNode); load with `--ros-args --params-file`.
# Every entry is declared with a description and range (see `ros2 param describe`).
# The defaults are the `paper` scenario's (scenarios/paper.yaml).
planner_node:
  ros__parameters:
    use_sim_time: true
    start_position: [0.0, 0.0, 0.0]       # NED [m], initial plan only (replans start at odometry)
    start_rpy: [0.0, 0.0, 0.0]            # [rad]
    goal_position: [20.0, 0.0, 0.0]       # NED [m]: the paper's goal (24)
    goal_rpy: [0.0, 0.0, 0.0]             # [rad]
    weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    actuation: underactuated
    steps: 200
    integrator: rkmk4                     # paper | rkmk4 | split4
    time_law: rest-to-rest                # uniform (paper (14)) | rest-to-rest
    stage: dynamic                        # dynamic (auv_planner/dynamic.py) | kinematic (the paper's plan alone)
    terminal_pitch: hold                  # hold (arrive with the keeper's tilt) | free (the cheapest pitch)
    steady_disturbance: [1.0, 1.0, 5.0, 0.0, 0.0, 0.0]   # [N, N m] body frame, what the dynamic stage plans for
                                          # (the paper's constant disturbances; zeros: calm water)
    limit_fraction: 0.5                   # of the actuator limits, for the time law
    vehicle_file: ''                      # '' = auv_sim/config/remus100.yaml
    max_planning_time: 10.0               # [wall s] deadline of one plan (PlanningTimeout; the previous plan stays)
    reference_dt: 0.05                    # = the control step (controller_node.yaml dt): sampled exactly
    path_dt: 0.1
    reference_rate: 20.0                  # [Hz] of pose_ref / twist_ref / accel_ref
    start_time: 1.0                       # stamp of the initial plan's t = 0 (the sim's clock_start)
    plan_on_start: true
    world_frame: map_ned
    body_frame: base_link_frd
    diagnostics_period: 1.0
    markers:
      rate: 5.0                           # [Hz] of planner/markers on the node clock (0 = off)
      force_scale: 0.1                    # [m/N] length of the disturbance arrows
    log_file: ''                          # JSON summary of each successful plan ('' = off)
    max_stamp_lead: 1.0                   # [s] odometry stamped further ahead of the node clock is dropped
