# A 6 N lateral push from 2 s: beyond planar3's attainable set. The largest lateral
# disturbance it can hover against, level, is 4.48 N (LP of
# modular_vtol_model.analysis.hover.max_disturbance_force along +y), so the allocator saturates
# and the run reports it (saturated_fraction, saturated_intervals) and drifts away.
name: beyond_margin
duration: 8.0              # s
setpoint: {position: [0.0, 0.0, -1.0], yaw: 0.0}
divergence_threshold: 5.0  # m
disturbances:
  - {type: step, force: [0.0, 6.0, 0.0], start: 2.0}             # world NED (N)
