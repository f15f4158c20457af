# Robustness of the controller (issue 14): the paper's disturbances scaled 0.5-2x, the controller's model off
# by up to +-20 % per coefficient, random goals in a 40 m cube around the start.
#   auv-campaign campaigns/robustness.yaml --out out/campaigns/robustness
# 200 draws x 2 variants x 180 s = 72,000 simulated vehicle-seconds (180 s: the plans to these goals take
# 30-120 s, T_f median 65 s, so most runs hold their goal for a minute or more: success is judged on the mean
# hold error over the last 60 s, issue 19; a run whose plan outlasts the 180 s is unfinished, not scored).
campaign:
  name: robustness
  description: "Scenario paper with disturbance force amplitudes x 0.5-2, a per-coefficient model mismatch of up to +-20 % (model scale 1.2 with a seed per run), goals uniform in [-20, 20]^3 m; variants full and no-observer."
  scenario: paper
  duration: 180.0
  samples: 200
  seed: 14
  success_threshold_m: 0.3
  grid:
    variant: [full, no-observer]
    model_scale: [1.2]
  sample:
    disturbance_scale: {uniform: [0.5, 2.0]}
    model_seed: {integers: [0, 1000000]}
    goal.xyz: {uniform: [[-20, 20], [-20, 20], [-20, 20]]}
