# Holding the goal against what physics allows (issue 19): the paper's goal (24), the paper's disturbance
# forces x 0.5-2, the controller's model off by up to +-20 % per coefficient, the full controller.
#   auv-campaign campaigns/hold.yaml --out out/campaigns/hold
# 100 draws x 160 s = 16,000 simulated vehicle-seconds (T_f = 41.5 s: the last 60 s, over which a run's
# success is judged, start 58.5 s after the hold does). Each run's achievable steady error
# (auv_sim.steady_state on the plant under the draw's mean disturbance) is a column beside the achieved one.
campaign:
  name: hold
  description: "Scenario paper (goal (24)) with the disturbance force amplitudes x 0.5-2 and a per-coefficient model mismatch of up to +-20 % (model scale 1.2 with a seed per run); the full controller; 160 s."
  scenario: paper
  duration: 160.0
  samples: 100
  seed: 19
  success_threshold_m: 0.3
  grid:
    variant: [full]
    model_scale: [1.2]
  sample:
    disturbance_scale: {uniform: [0.5, 2.0]}
    model_seed: {integers: [0, 1000000]}
