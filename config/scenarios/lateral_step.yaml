# A 1 N lateral push (world NED +y, east) from 2 s to 7 s: inside planar3's margin
# (its largest level-hover lateral disturbance is 4.48 N, modular_vtol_model.analysis.hover).
# A fully actuated vehicle rejects it with the vanes, attitude level (Section V).
name: lateral_step
duration: 12.0             # s
setpoint: {position: [0.0, 0.0, -1.0], yaw: 0.0}
actuators:
  thrust_time_constant: 0.02   # s, first-order thrust lag
  vane_rate_limit: 10.0        # rad/s
disturbances:
  - {type: step, force: [0.0, 1.0, 0.0], start: 2.0, end: 7.0}   # world NED (N)
