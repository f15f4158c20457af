# Plans the underactuated vehicle can fly (issue 18): random goals in the paper's disturbances, the
# paper's plan alone (variant kinematic-plan) against the dynamic stage (variant
# dynamic-plan).  The manoeuvre error (max over 5 s..T_f) is what the plan's feasibility decides.
#   auv-campaign campaigns/goals-paper.yaml --out out/campaigns/goals-paper
campaign:
  name: goals-paper
  description: "Scenario paper (the paper's disturbances), goals uniform in [-20, 20]^3 m heading north, 180 s; the kinematic plan (kinematic-plan) against the dynamic stage (dynamic-plan)."
  scenario: paper
  duration: 180.0
  samples: 60
  seed: 3
  success_threshold_m: 0.4
  grid:
    variant: [kinematic-plan, dynamic-calm-plan, dynamic-plan]
  sample:
    goal.xyz: {uniform: [[-20, 20], [-20, 20], [-20, 20]]}
