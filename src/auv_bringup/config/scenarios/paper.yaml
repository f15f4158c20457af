# Scenario "paper" (format: auv_bringup/scenarios.py).  The paper's mission (section 3): goal (24), the paper's disturbances, underactuated (X, M, N).
scenario:
  name: paper
  description: "The paper's mission (section 3): goal (24), the paper's disturbances, underactuated (X, M, N)."
  start: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}        # NED [m], Fossen zyx roll-pitch-yaw [deg]
  goal: {xyz: [20.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
  actuation: underactuated
  planner:
    weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    steps: null          # null: the planner's default (auv_planner/config/planner.yaml)
    integrator: null
    time_law: rest-to-rest
    # Fraction of the actuator limits the plan may use: the rest is the outer loop's authority
    # to cancel disturbances (the paper's reach 15 N in surge against a 7 N thruster) and to trim
    # for the net heave force where the plan is slow (3.9 N of thrust at rest).  On `paper`, median
    # max error over 5 s..T_f for 0.3 / 0.4 / 0.45 / 0.5 / 0.7 / 1.0: 0.46 / 0.39 / 0.35 / 0.42 / 0.55
    # / 1.19 m (benchmarks/mission.py --only fraction --full-sweep: seeds 0-19).
    limit_fraction: 0.45
  disturbances: paper
  seed: 0
  duration: 100.0       # [s], the paper's run
  plant_dt: 0.01        # [s]
  control_dt: 0.05      # [s], 20 Hz (results within a few % of 100 Hz at a fifth of the work: benchmarks/mission.py)
  controller: {}        # controller settings over controller_node.yaml (e.g. {K0: 3.0, los.lookahead: 2.0})
  model: {scale: 1.0, seed: null}   # controller model = plant model
