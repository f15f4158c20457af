# Controller defaults (auv_controller.core.ControllerConfig); SI units, radians.
# Read by the batch runner and the controller node; a scenario may override any entry.
controller:
  dt: 0.01              # control step [s] (100 Hz, the plant step)
  # Outer-loop gain k3 of (22), > 1/2, per axis u v w p q r [N s/m, N m s/rad].
  # Time constants M_ii / k3_i: surge 31.4/30 ~ 1 s, sway/heave 66/40 ~ 1.6 s, pitch/yaw 8.3/20 ~ 0.4 s.
  k3: [30.0, 40.0, 40.0, 2.0, 20.0, 20.0]
  # Observer gain K0 of (16)-(17) [1/s]: bandwidth of d_hat' = K0 (d - d_hat).
  K0: 2.0
  observer: true
  observer_hold: foh
  guidance: auto        # los (underactuated) / pose-full (fully actuated); or paper (no pose feedback)
  guidance_params:
    los: {lookahead: 3.0, k_x: 0.4, du_max: 0.6, k_R: 1.0, psi_max: 1.0471975511965976,
          theta_max: 0.6108652381980153, u_min: 0.3, crab: observer}
    pose-full: {k_p: 0.5}
