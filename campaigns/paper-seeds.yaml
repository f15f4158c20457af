# The paper's mission over 100 disturbance seeds, each controller variant (issue 14).
#   auv-campaign campaigns/paper-seeds.yaml --out out/campaigns/paper-seeds
# 400 runs x 100 s = 40,000 simulated vehicle-seconds; every run is `auv-mission --batch --scenario paper
# --variant V --seed S` (the worst runs are listed in summary.json with that command).
campaign:
  name: paper-seeds
  description: "Scenario paper (goal (24), the paper's disturbances, underactuated) over seeds 0-99, the four controller variants."
  scenario: paper
  duration: 100.0
  success_threshold_m: 0.3
  grid:
    variant: [full, no-observer, no-pose-feedback, paper-literal]
    seed: {range: [0, 100]}
