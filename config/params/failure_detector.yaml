# failure_detector parameters (ROS 2 parameter file). Units: N, N m, s, sigma (standard deviations).
#   ros2 run modular_vtol_allocator failure_detector --ros-args --params-file \
#     $(ros2 pkg prefix modular_vtol_allocator)/share/modular_vtol_allocator/config/params/failure_detector.yaml
# All are read at configure (read-only).
/**:   # any node name, any namespace (ROS 2 wildcard)
  ros__parameters:
    # the formation the graph starts on (version 0), the allocator's; package://PKG/PATH: a file
    # of an installed package (any working folder); a plain path is relative to the working folder
    vehicle_file: package://modular_vtol_model/config/vehicles/planar3.yaml
    world_frame: odom                # ENU (REP-103); odom_ned for NED
    body_frame: base_link            # FLU (REP-103); base_link_frd for FRD (odom child frame)
    expected_rate: 200.0             # Hz, the controller rate the samples arrive at (diagnostics); 0 = none
    diagnostics_period: 0.5          # s
    stuck_settle_time: 0.3           # s from a stuck actuator's declaration to its update (a stopped fan: at once)
    # the commands answering odometry sample k act from sample k + command_delay: 1 for a
    # free-running sim (it steps right after publishing, with the commands it has), 0 for lockstep
    command_delay: 1
    # the detector (modular_vtol_allocator/estimation/failure_detection.py); the noise model is
    # that of config/scenarios/gusts.yaml
    force_std: [0.3, 0.3, 0.15]      # N, fault-free force residual per body FRD axis
    torque_std: [0.02, 0.02, 0.01]   # N m, fault-free torque residual per body FRD axis
    filter_time_constant: 0.03       # s, low-pass on the residual and the commands
    baseline_time_constant: 2.0      # s, slow baseline taken off the residual (steady wind, model error)
    threshold: 6.0                   # sigma, CUSUM reference
    persistence: 0.05                # sigma s, CUSUM decision level (the alarm)
    min_fit: 0.8                     # share of the whitened residual a hypothesis must explain, in (0, 1]
    isolation_margin: 4.0            # sigma by which the best column of B_FA beats the second (the declaration)
    held_isolation_margin: 20.0      # the same once the formation holds a failure (a second fault, in the recovery)
    held_confirmation_time: 0.5      # s such a second fault must stay isolated, sample after sample
    stopped_fraction: 0.1            # a thrust held below this fraction of T_hov is a stopped fan
    value_memory: 0.1                # s, forgetting time constant of the held-value estimate
    # what the actuators make of the commands: those of the shipped scenarios' `actuators:`
    # (config/scenarios/*.yaml); `modular-vtol run` and `demo` set them to their scenario's
    thrust_time_constant: 0.02       # s, first-order thrust lag (0 = none)
    vane_rate_limit: 10.0            # rad/s, largest vane speed (0 = none)
    # samples the commands may act later than command_delay says (a free-running sim on a
    # loaded machine usually takes them up to 7 control periods late; the rarer lags of up
    # to 34 are left to held_isolation_margin and held_confirmation_time); 0 = exactly then
    command_lag: 8
    learning_time: 0.25              # s of quiet flight the baseline is learnt over (start, a new vehicle)
