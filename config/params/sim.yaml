# sim_node parameters (ROS 2 parameter file). `modular-vtol run` adds vehicle_file,
# scenario_file, real_time_factor, lockstep and use_sim_time.
/**:   # any node name, any namespace (ROS 2 wildcard)
  ros__parameters:
    vehicle_file: ""            # path of a vehicle YAML (required)
    scenario_file: ""           # optional scenario YAML (disturbances, payload, initial state)
    time_step: 0.001            # s, plant step
    publish_rate: 200.0         # Hz of simulated time: odom, true_wrench, disturbance_wrench, /clock
    real_time_factor: 1.0       # 1 = wall clock, 0 = as fast as possible
    lockstep: false             # wait for the module_commands answering each odom
    lockstep_timeout: 1.0       # s (wall) to wait for them before stepping anyway
    world_frame: odom           # ENU (REP-103); odom_ned for NED
    body_frame: base_link       # FLU (REP-103); base_link_frd for FRD
