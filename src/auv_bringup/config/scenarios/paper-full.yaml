# Scenario "paper-full" (format: auv_bringup/scenarios.py).  The paper's mission, fully actuated vehicle (all six axes).
scenario:
  name: paper-full
  description: "The paper's mission, fully actuated vehicle (all six axes)."
  start: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}        # NED [m], Fossen zyx roll-pitch-yaw [deg]
  goal: {xyz: [20.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
  actuation: full
  planner:
    weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    steps: null          # null: the planner's default (auv_planner/config/planner.yaml)
    integrator: null
    time_law: rest-to-rest
    # Fraction of the actuator limits the plan may use: the rest is the outer loop's authority
    # to cancel disturbances (the paper's reach 15 N in surge against a 7 N thruster).  0.4 here
    # (0.45 underactuated): at 0.5 the plan's 3.5 N of thrust plus the paper's surge disturbance
    # saturate X for 29 % of the manoeuvre, where no observer can help (benchmarks/mission.py
    # --only observer --full-sweep, seeds 0-19: the observer cuts the manoeuvre's RMS velocity
    # error 2.4x at 0.5, 3.4x at 0.4, medians; T_f 39.3 s -> 44.0 s).
    limit_fraction: 0.4
  disturbances: paper
  seed: 0
  duration: 100.0       # [s], the paper's run
  plant_dt: 0.01        # [s]
  control_dt: 0.05      # [s], 20 Hz (results within a few % of 100 Hz at a fifth of the work: benchmarks/mission.py)
  controller: {}        # controller settings over controller_node.yaml (e.g. {K0: 3.0, los.lookahead: 2.0})
  model: {scale: 1.0, seed: null}   # controller model = plant model
