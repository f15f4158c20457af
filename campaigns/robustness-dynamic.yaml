# The robustness campaign (issue 14's) with the planner's dynamic stage against the paper's plan (issue 18):
# the paper's disturbances scaled 0.5-2x, the controller's model off by up to +-20 % per coefficient, random
# goals in a 40 m cube; the first 100 of robustness.yaml's draws (the same seed, so the same goals and
# disturbances), variants kinematic-plan (the paper's plan alone) and dynamic-plan.
#   auv-campaign campaigns/robustness-dynamic.yaml --out out/campaigns/robustness-dynamic
# 100 draws x 2 variants x 180 s; about 5 min on 2 workers.
campaign:
  name: robustness-dynamic
  description: "Scenario paper with disturbance force amplitudes x 0.5-2, a per-coefficient model mismatch of up to +-20 % (model scale 1.2 with a seed per run), goals uniform in [-20, 20]^3 m; the kinematic plan (kinematic-plan) against the dynamic stage (dynamic-plan)."
  scenario: paper
  duration: 180.0
  samples: 100
  seed: 14
  success_threshold_m: 0.3
  grid:
    variant: [kinematic-plan, dynamic-calm-plan, dynamic-plan]
    model_scale: [1.2]
  sample:
    disturbance_scale: {uniform: [0.5, 2.0]}
    model_seed: {integers: [0, 1000000]}
    goal.xyz: {uniform: [[-20, 20], [-20, 20], [-20, 20]]}
