# The README's demo (scripts/demo): planar3 hovering 1 m up, a 1 N lateral push inside
# its margin (rejected with the vanes, attitude level), then a 6 N push beyond the
# largest lateral force it can resist level (4.48 N, modular_vtol_model.analysis.hover), which
# saturates the allocator, then recovery.
name: demo
duration: 20.0             # s
setpoint: {position: [0.0, 0.0, -1.0], yaw: 0.0}      # world NED (m), rad
actuators:
  thrust_time_constant: 0.02   # s, first-order thrust lag
  vane_rate_limit: 10.0        # rad/s
disturbances:
  - {type: step, force: [0.0, 1.0, 0.0], start: 3.0, end: 8.0}     # world NED (N): 1 N east
  - {type: step, force: [0.0, 6.0, 0.0], start: 10.0, end: 13.0}   # 6 N east, beyond the margin
