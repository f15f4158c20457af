# Defaults of controller_node (auv_controller.node.ControllerNode); load with `--ros-args --params-file`.
# Every entry is declared with a description and range (see `ros2 param describe /controller_node k3`).
# The controller settings (dt .. pose_full) are auv_controller/settings.py's table; the batch runner
# reads them from this file too, so the node and the batch loop start from the same numbers.
# SI units, radians.  A change of a setting on a running node rebuilds the core, bumpless (transfer_time).
controller_node:
  ros__parameters:
    use_sim_time: true
    # ---- controller settings (auv_controller.settings.SETTINGS)
    dt: 0.05                      # control step [s] (read-only); the mission sets it from the scenario's control_dt
    # Outer-loop gain k3 of (22), > 1/2, per axis u v w p q r [N s/m, N m s/rad].
    # Time constants M_ii / k3_i: surge 31.4/60 ~ 0.5 s, sway/heave 66/80 ~ 0.8 s, roll 0.25/4 ~ 0.06 s,
    # pitch/yaw 8.3/40 ~ 0.2 s; k3 h / M_ii <= 0.8 at the 20 Hz control step (discrete-time stable).
    # Halving them costs 10 % (underactuated) to 60 % (fully actuated) in velocity error.
    k3: [60.0, 80.0, 80.0, 4.0, 40.0, 40.0]
    # Observer gain K0 of (16)-(17) [1/s] per axis: bandwidth of d_hat' = K0 (d - d_hat).  On the paper's
    # disturbances the smooth-part error ratio is 0.64, 0.47, 0.29, 0.20, 0.21, 0.29 for K0 = 0.5, 1, 2,
    # 4, 8, 16 (lag against the white random part; benchmarks/mission.py observer_gain_sweep).
    K0: [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]
    observer: true
    observer_hold: foh            # foh | zoh (the paper read literally)
    guidance: auto                # los (underactuated) / pose-full (fully actuated); or paper (no pose feedback)
    feedforward: step-average     # instant (the paper's M V*'(t)) | step-average
    # A live change of these settings (ros2 param set) keeps the running state (the observer's estimate, the
    # hold, the guidance filters) and fades the old settings' wrench demand into the new one's over this time
    # (ControllerCore.continue_from): a gain acts on a live error at once, so without it k3 x 1.5 while
    # holding moves X by up to 45 % of its limit in one step.  0: at once.
    transfer_time: 3.0            # [s]
    los:                          # underactuated LOS guidance (auv_controller.guidance.UnderactuatedLOS)
      lookahead: 1.5              # [m]
      k_x: 0.4                    # [1/s]
      du_max: 0.6                 # [m/s]
      k_R: 1.0                    # [1/s]
      psi_max: 1.0471975511965976     # 60 deg
      theta_max: 0.6108652381980153   # 35 deg
      u_min: 0.3                  # [m/s]
      crab: observer              # observer | measured | none
      crab_time_constant: 1.0     # [s]
      hold_mode: loiter           # loiter | shuttle | none
      loiter_radius: 1.0          # [m]
      loiter_speed: 0.2           # [m/s]
      u_hold: 0.3                 # [m/s]
      hold_band: 0.3              # [m]
      # Pitch trim for the net heave force (buoyancy, d_hat_Z, planned acceleration): at rest the hover
      # tilt, at speed an angle of attack; crab: the heave crab angle of the law before issue 12.
      trim: pitch                 # pitch | crab
      trim_max: 1.0471975511965976    # 60 deg; and the hydrostatic pitch moment leaves trim_moment_margin of M_max
      trim_moment_margin: 0.5     # [N m]
      trim_step: 0.05             # [rad] per control step
      trim_reverse_max: 0.17      # [rad] (10 deg) at most against the buoyancy: braking slowly must not flip the nose up
    pose_full:                    # fully actuated pose feedback (auv_controller.guidance.FullPoseFeedback)
      k_p: 0.5                    # [1/s]
    # Once the reference holds the goal (after T_f): auto = station when underactuated, guidance (the
    # law's own hold: los.hold_mode) when fully actuated.
    hold: auto                    # auto | station | guidance
    station:                      # station keeping (auv_controller.station_keeping.StationKeeping)
      mode: auto                  # auto (the best steady state for the estimated disturbance) | hover | loiter
      yaw_rate: 0.25              # [rad/s] spin of the fixed hover (mode hover; auto without an observer)
      k_x: 0.4                    # [1/s] along-body position gain
      du_max: 0.3                 # [m/s]
      omega_z: 0.3                # [rad/s] body-z position loop through the tilt of the buoyancy
      zeta_z: 0.9
      f_z_max: 3.0                # [N]
      k_i: 0.05                   # [1/s] depth trim (the tilt pushes down far less than up)
      f_i_max: 7.0                # [N] bound of the trim force: the whole net buoyancy
      k_R: 1.0                    # [1/s] tilt gain
      pitch_max: 1.0471975511965976   # 60 deg; and W z_G sin(theta) leaves moment_margin of M_max (47.6 deg)
      moment_margin: 0.5          # [N m] of M_max the fixed hover's hydrostatic pitch moment leaves free
      pitch_margin: 0.1           # [N m] of M_max left to the feedback by a chosen steady state
      yaw_margin: 0.2             # [N m] of N_max left to the feedback by a chosen steady state
      thrust_margin: 0.5          # [N] of X_max left to the feedback by a chosen steady state
      tilt_margin: 0.05           # [N m] the depth loop tilts on until the pitch moment leaves this of M_max
      hover_pitch_margin: 0.7     # [N m] ... but a hover leaving this of M_max within hover_slack of the least radius
      k_y: 0.1                    # [1/s] sway trim: zeroes the mean body-y error of a spinning hover
      du_y_max: 0.03              # [m/s] bound of its surge offset (the mean backward surge it answers: 0.01-0.02)
      hover_slack: 0.02           # [m] hover while within this of the best circle
      switch_margin: 0.05         # [m] a new choice reverses the spin only for this much less radius
      u_steady_max: 0.1           # [m/s] faster steady circles rest on lift: loiter instead
      blend_time: 8.0             # [s] smooth switch from tracking and between holds (no step in tau)
      filter_time: 2.0            # [s] low-pass of d_hat for the tilt
      decision_time: 20.0         # [s] averaging of d_hat for the choice of the steady state
      decision_period: 10.0       # [s] the choice is reconsidered this often ...
      decision_tolerance: 0.5     # [N] ... and made again when the estimate moved by more than this
      loiter_radius: 0.2          # [m] loiter where no steady state exists
      loiter_speed: 0.07          # [m/s]
    # ---- the node
    actuation: underactuated
    vehicle_file: ''              # '' = auv_sim/config/remus100.yaml
    model_scale: 1.0              # model mismatch: scale of inertia and hydrodynamics
    model_seed: -1                # >= 0: random per-coefficient mismatch
    watchdog_timeout: 0.5         # [s] of node time
    wait_log_period: 3.0          # [wall s] log what the node waits for (no odometry, no reference) at most this often
    max_stamp_lead: 1.0           # [s] odometry stamped further ahead of the node clock is dropped (> sim clock_period)
    reference_source: auto        # auto | trajectory | stream
    world_frame: map_ned
    body_frame: base_link_frd
    diagnostics_period: 1.0
    keep_history: true            # the control history: bounded (history_length in memory, or streamed to log_file)
    history_length: 60.0          # [s] of history kept in memory without log_file (~450 B per control step)
    log_file: ''
