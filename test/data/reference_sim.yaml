# sim_node parameters of the reference run (scripts/make-reference-bag); files are
# relative to the repository root.
/**/sim_node:
  ros__parameters:
    vehicle_file: config/vehicles/planar3.yaml
    scenario_file: config/scenarios/gusts.yaml
    time_step: 0.001
    publish_rate: 200.0
    real_time_factor: 1.0
    lockstep: false
    lockstep_timeout: 1.0
    world_frame: odom
    body_frame: base_link
