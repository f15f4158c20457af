# The mission's fixed settings, one section per node (what makes the four nodes one lockstep,
# sim-time mission).  Each node starts from its own package defaults (config/<node>.yaml of its
# package); these come on top; the scenario's values come on top of these
# (auv_bringup.graph.scenario_parameters).  Read by launch/mission.launch.py and by the mission
# runners (auv-mission, in one process or one process per node): the same table, auv_bringup.graph.
planner_node:
  ros__parameters:
    use_sim_time: true
    plan_on_start: true          # plan the scenario's start -> goal at once, before the sim starts
    reference_rate: 10.0         # [Hz] of pose_ref / twist_ref / accel_ref (= 1 / sim clock_period)
    start_time: 1.0              # the initial plan's t = 0 stamp (= sim clock_start)
    # the batch runner's deadline (auv_planner config/planner.yaml max_time): a goal plans, or fails, alike in
    # every mode (the lockstep holds the world while it plans)
    max_planning_time: 30.0
controller_node:
  ros__parameters:
    use_sim_time: true
    reference_source: trajectory # sample planner/reference at the odometry stamps: reproduces the batch run
    keep_history: false          # an open-ended launch; the mission runner keeps it (it reads the history)
sim_node:
  ros__parameters:
    use_sim_time: true
    clock_start: 1.0             # [s] first stamp (time 0 means "no clock yet" to rclpy)
    # /clock every 0.1 s of sim time, not with every step: the nodes use the clock only for their timers
    # (the planner's reference stream, diagnostics, the 0.5 s watchdog), never for the control step, and
    # each /clock message costs every node a callback (measured: benchmarks/ros.py).
    clock_period: 0.1
    lockstep: true               # step only when the wrench stamped for the step has arrived
    initial_nu: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    keep_history: false          # as controller_node
recorder_node:
  ros__parameters:
    use_sim_time: true           # stamp the bag with the sim's /clock
    topics: [all]                # every contract topic and /clock
    storage: mcap
