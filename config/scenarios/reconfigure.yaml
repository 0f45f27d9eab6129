# Reconfiguration in flight, for config/vehicles/ring8.yaml: hover 1 m up, pick up a
# 0.5 kg payload 5 cm off the centre at 3 s, then module 4's fan stops at 6 s.
# `modular-vtol demo --scenario reconfigure` flies it as a ROS graph, `simulate --scenario
# reconfigure` headless; `vehicle:` names the vehicle they fly (a file of the shipped
# config/vehicles, or a package:// URL; a command's own vehicle, --config or CONFIG,
# overrides it).
# ring8 survives that: `modular-vtol analyze config/vehicles/ring8.yaml --failures
# --payload-mass 0.5 --payload-position 0.05 0 0` gives an N-1 margin of +0.44 (worst
# single failure: module 4 thrust lost, the one stopped here). planar3 does not survive a
# stopped fan (two fans cannot lift 4.5 kg) and cannot even lift this payload unless its
# controller and allocator are told of it (T_hov grows by 1.63 N > T_bar = 1.2 N).
#
# informed: true gives the controller and the allocator each event's formation update at
# its time (modular_vtol_sim.loop.closed_loop); set it to false to see the same flight
# flown on the vehicle they started with, as until an estimator or detector speaks.
name: reconfigure
vehicle: ring8.yaml        # the shipped config/vehicles/ring8.yaml
duration: 12.0             # s
setpoint: {position: [0.0, 0.0, -1.0], yaw: 0.0}     # world NED (m), rad
actuators:
  thrust_time_constant: 0.02   # s, first-order thrust lag
  vane_rate_limit: 10.0        # rad/s
events:
  - {time: 3.0, attach_payload: {mass: 0.5, position: [0.05, 0.0, 0.0]}}   # kg, structure FRD (m), at rest
  - {time: 6.0, stop_fan: 4}                                              # T = 0, its vanes make nothing
informed: true
