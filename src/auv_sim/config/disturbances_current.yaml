# Ocean current only: a constant 0.2 m/s northward current plus uuv_simulator's first-order
# Gauss-Markov model (uuv_world_plugins GaussMarkovProcess: mean, min, max, mu, noise) of the
# speed and the horizontal/vertical angles.  Angles: horizontal = direction the water flows to,
# clockwise from north; vertical positive down.  Values are illustrative (uuv_simulator's
# launch examples use similar magnitudes), not from the paper.
disturbances:
  current_constant:
    enabled: true
    velocity_ned: [0.2, 0.0, 0.0]
  current_gauss_markov:
    enabled: true
    hold_time: 0.1                                # s; the process updates every 0.1 s
    speed: {mean: 0.1, min: 0.0, max: 0.3, mu: 0.05, noise: 0.02}
    horizontal_angle: {mean: 1.5707963267948966, min: 1.0, max: 2.1, mu: 0.05, noise: 0.02}
    vertical_angle: {mean: 0.0, min: -0.1, max: 0.1, mu: 0.05, noise: 0.005}
