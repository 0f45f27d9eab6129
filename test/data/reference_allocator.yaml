# allocator_node parameters of the reference run (scripts/make-reference-bag); files are
# relative to the repository root.
/**/allocator_node:
  ros__parameters:
    vehicle_file: config/vehicles/planar3.yaml
    mode: fa
    body_frame: base_link
    priorities:
    - tx,ty,tz
    - fx,fy
    - fz
    wrench_weights:
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    - 1.0
    input_weights:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    preferred_input:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    thrust_rate_limit: 0.0
    vane_rate_limit: 0.0
    failed_modules:
    - -1
    setpoint_timeout: 3600.0
    watchdog_period: 0.01
    diagnostics_period: 0.5
