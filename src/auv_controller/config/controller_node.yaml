# Defaults of controller_node (auv_controller.node.ControllerNode); load with `--ros-args --params-file`.
# The gains live in controller.yaml (shared with the batch runner); override them here with
# controller_overrides, e.g. "{k3: [30.0, 40.0, 40.0, 2.0, 20.0, 20.0], guidance: paper}".
controller_node:
  ros__parameters:
    use_sim_time: true
    controller_file: ''           # '' = auv_controller/config/controller.yaml
    controller_overrides: '{}'
    actuation: underactuated
    vehicle_file: ''              # '' = auv_sim/config/remus100.yaml
    model_scale: 1.0              # model mismatch: scale of inertia and hydrodynamics
    model_seed: -1                # >= 0: random per-coefficient mismatch
    watchdog_timeout: 0.5         # [s] of node time
    reference_source: auto        # auto | trajectory | stream
    world_frame: map_ned
    body_frame: base_link_frd
    diagnostics_period: 1.0
    keep_history: true          # the run history in memory (about 1 kB per step: false for open-ended runs)
    log_file: ''
