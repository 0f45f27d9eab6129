# payload_estimator parameters (ROS 2 parameter file). Units: kg, m, N, N m, s.
#   ros2 run modular_vtol_allocator payload_estimator --ros-args --params-file \
#     $(ros2 pkg prefix modular_vtol_allocator)/share/modular_vtol_allocator/config/params/payload_estimator.yaml
# All are read at configure (read-only).
/**:   # any node name, any namespace (ROS 2 wildcard)
  ros__parameters:
    # the formation the graph starts on (version 0), the allocator's; package://PKG/PATH: a file
    # of an installed package (any working folder); a plain path is relative to the working folder
    vehicle_file: package://modular_vtol_model/config/vehicles/planar3.yaml
    world_frame: odom                # ENU (REP-103); odom_ned for NED
    body_frame: base_link            # FLU (REP-103); base_link_frd for FRD (odom child frame, achieved_wrench)
    expected_rate: 200.0             # Hz, the controller rate the samples arrive at (diagnostics); 0 = none
    diagnostics_period: 0.5          # s
    # when to publish a formation update (once the estimate has converged)
    mass_threshold: 0.05             # kg away from the formation's payload mass (no payload: 0 kg)
    position_threshold: 0.02         # m away from its lateral position (x, y; z is not observable in hover)
    # the estimator (modular_vtol_allocator/estimation/payload.py)
    filter_time_constant: 0.05       # s, low-pass on every term of the force and torque balance (eq. 9)
    memory: 0.25                     # s, forgetting time constant of the least squares
    force_noise: 0.2                 # N, standard deviation of a force row
    torque_noise: 0.02               # N m, standard deviation of a torque row
    prior_mass_std: 5.0              # kg, prior on the payload mass (about 0): weak
    prior_moment_std: 0.5            # kg m, prior on the first moments s_x, s_y (about 0): weak
    prior_height: 0.0                # m, prior height below the formation's centre of mass (structure FRD z)
    prior_height_moment_std: 0.005   # kg m, hold on s_z - m_p z0 (1 cm at 0.5 kg): the height is unobservable in hover
    min_mass: 0.02                   # kg, smallest payload reported
    mass_tolerance: 0.01             # kg, converged: mass standard deviation and spread below this
    offset_tolerance: 0.005          # m, and each lateral offset's
    stability_window: 0.25           # s, over which the spread is taken
