# allocator_node parameters (ROS 2 parameters file). Units: N, N m, rad, s.
/**:   # any node name, any namespace (ROS 2 wildcard)
  ros__parameters:
    # read at start-up (read-only); package://PKG/PATH: a file of an installed package (any working
    # folder); a plain path is relative to the working folder
    vehicle_file: package://modular_vtol_model/config/vehicles/planar3.yaml
    mode: fa                                     # fa: 6-D wrench (eq. 10); vt: thrust + torques (eq. 11)
    body_frame: base_link                        # FLU (REP-103); base_link_frd is accepted too
    priorities: ['tx,ty,tz', 'fx,fy', 'fz']      # most important first (vt: drop fx,fy)
    wrench_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # W_v per component inside a level (1/N, 1/(N m))
    input_weights: [0.0, 0.0, 0.0, 0.0]          # W_u per [T, ax, ay, az]; all 0 = 1/range (default)
    preferred_input: [0.0, 0.0, 0.0, 0.0]        # u_pref [T, ax, ay, az]; T = 0 means hover T_hov
    thrust_rate_limit: 0.0                       # N/s, 0 = unlimited
    vane_rate_limit: 0.0                         # rad/s, 0 = unlimited
    failed_modules: [-1]                         # module indices; -1 = none (ROS arrays cannot be empty)
    setpoint_timeout: 0.1                        # s without a valid setpoint -> hover output + WARN
    failsafe_hold: 0.5                           # s of hover output after the timeout, then none + ERROR (0: stop at once)
    max_setpoint_scale: 10.0                     # setpoints with |f| or |tau| above this x the attainable maximum are rejected
    max_solve_time: 0.0004                       # s per allocation (a cut-short answer stays feasible; counted on diagnostics)
    watchdog_period: 0.01                        # s
    diagnostics_period: 0.5                      # s
    realtime_priority: 0                         # SCHED_FIFO 1-99 for every thread (needs CAP_SYS_NICE); 0 = normal scheduler
