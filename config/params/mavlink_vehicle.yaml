# mavlink_vehicle parameters (ROS 2 parameter file): the simulator as a MAVLink vehicle.
#   ros2 run modular_vtol_sim mavlink_vehicle --ros-args --params-file \
#     $(ros2 pkg prefix modular_vtol_sim)/share/modular_vtol_sim/config/params/mavlink_vehicle.yaml
/**:   # any node name, any namespace (ROS 2 wildcard)
  ros__parameters:
    url: udpout:127.0.0.1:14550      # where the ground station listens (or udpin:127.0.0.1:PORT)
    system_id: 1                     # MAVLink system id of the simulated vehicle
    gcs_system_id: 0                 # its ground station's system id; 0 = the first that speaks.
                                     # Locked to that id and address once heard: others are ignored
    state_rate: 30.0                 # Hz of ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED, ODOMETRY
    state_timeout: 0.5               # s: odom older than this is stale, the state streams stop
    request_message_budget: 10.0     # MAV_CMD_REQUEST_MESSAGE answered per second; the excess gets
                                     # MAV_RESULT_TEMPORARILY_REJECTED. SET_MESSAGE_INTERVAL takes
                                     # -1 (off), 0 (default) or >= 10000 us; anything else is DENIED
    loop_rate: 100.0                 # Hz: receive and send
    diagnostics_period: 1.0          # s
    world_frame: odom                # frame ids odom is read in: ENU (REP-103), odom_ned for NED
    body_frame: base_link            # FLU (REP-103), base_link_frd for FRD
