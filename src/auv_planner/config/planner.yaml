# Defaults of auv_planner.planner.plan() and the auv-plan CLI (overridden by arguments).
planner:
  steps: 128                    # total integrator steps N over the virtual time s in [0, 1]
  integrator: rkmk4             # 'paper' (the paper's scheme, order 1) or 'rkmk4' (order 4)
  time_law: uniform             # 'uniform' (paper (14)) or 'rest-to-rest'
  margin: 1.0                   # fraction of the actuator limits the time law may use
  segments: 32                  # multiple-shooting segments (a divisor of steps is used)
  mesh: graded                  # 'graded' (joints clustered at the ends) or 'uniform' (h = 1/N)
  tol: 1.0e-10                  # tolerance on the stacked shooting residual (2-norm)
  coarse_steps_per_segment: 2   # first solve at this many steps per segment, then refine
  max_time: 30.0                # seconds: plan() / auv-plan give up after this (PlanningTimeout, exit 3)
  max_iter: 120                 # Levenberg-Marquardt iterations per stage
  # 'dynamic': the underactuated vehicle's plan is a trajectory of its own dynamics (auv_planner/dynamic.py,
  # X, M, N within limits, Y = Z = K = 0), the paper's plan its first guess; 'kinematic': the paper's plan
  # alone (answer 'unchecked' for the underactuated vehicle: the Y, Z, K it needs are not applied), for
  # comparison and the paper-literal variant.
  stage: dynamic
