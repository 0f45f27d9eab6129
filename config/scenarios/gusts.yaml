# Seeded turbulence on force and torque plus a steady 0.3 N breeze from the north.
name: gusts
duration: 20.0             # s
setpoint: {position: [0.0, 0.0, -1.0], yaw: 0.0}
actuators:
  thrust_time_constant: 0.02   # s
  vane_rate_limit: 10.0        # rad/s
disturbances:
  - type: gust
    force_mean: [0.3, 0.0, 0.0]    # world NED (N)
    force_std: [0.3, 0.3, 0.15]    # world NED (N)
    torque_std: [0.02, 0.02, 0.01] # body FRD (N m)
    corner_frequency: 0.5          # Hz
    seed: 7
