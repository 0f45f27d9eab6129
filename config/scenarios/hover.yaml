# Hold 1 m above the origin, no disturbance.
name: hover
duration: 10.0             # s
setpoint: {position: [0.0, 0.0, -1.0], yaw: 0.0}     # world NED (m), rad
initial:
  position: [0.3, -0.2, -0.8]                        # start off the setpoint, world NED (m)
