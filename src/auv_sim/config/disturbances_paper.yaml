# The paper's disturbances (Henninger, von Ellenrieder, Biggs, section 3), body frame,
# d = [dX, dY, dZ, dK, dM, dN] in N and N m.  Each section can be switched off with
# `enabled: false`; an absent section is off.  A scenario file can embed this mapping under
# a top-level `disturbances:` key.
#
# "sinusoidal disturbances with 6-N amplitude and 0.13-Hz frequency, and constant disturbances
# with 1-N amplitude [on] surge and sway motions as well as uniformly distributed random signals
# with 8-N amplitude to surge, sway, and heave motions, and constant disturbance with 5-N
# amplitude to heave motion."
disturbances:
  sinusoid:
    enabled: true
    amplitude: [6.0, 6.0, 0.0, 0.0, 0.0, 0.0]     # N, surge and sway
    frequency_hz: 0.13
    phase_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]     # not given in the paper: 0
  constant:
    enabled: true
    value: [1.0, 1.0, 5.0, 0.0, 0.0, 0.0]         # N: 1 N surge and sway, 5 N heave (+ = down)
  random:
    enabled: true
    distribution: uniform
    amplitude: [8.0, 8.0, 8.0, 0.0, 0.0, 0.0]     # half-range: uniform on [-8, 8] N
    hold_time: null                               # s; null = the simulation step dt
  current_constant:
    enabled: false
    velocity_ned: [0.0, 0.0, 0.0]                 # m/s
  current_gauss_markov:
    enabled: false
