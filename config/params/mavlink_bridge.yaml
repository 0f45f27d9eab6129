# mavlink_bridge parameters (ROS 2 parameter file):
#   ros2 run modular_vtol_allocator mavlink_bridge --ros-args --params-file \
#     $(ros2 pkg prefix modular_vtol_allocator)/share/modular_vtol_allocator/config/params/mavlink_bridge.yaml
/**:   # any node name, any namespace (ROS 2 wildcard)
  ros__parameters:
    # package://PKG/PATH: a file of an installed package (any working folder); plain paths are
    # relative to the working folder.
    # actuator -> autopilot output map (required)
    output_map_file: package://modular_vtol_allocator/config/mavlink/planar3_ardupilot.yaml
    # optional: the map must cover its modules
    vehicle_file: package://modular_vtol_model/config/vehicles/planar3.yaml
    link_urls: [""]                  # optional overrides 'LINK=URL', e.g. ['fc=udpin:127.0.0.1:14540']
    source_system: 255               # our system id; ArduPilot obeys overrides only from MAV_GCS_SYSID
    source_component: 191            # MAV_COMP_ID_ONBOARD_COMPUTER, as MAVROS
    heartbeat_period: 1.0            # s (1 Hz, as MAVROS)
    link_timeout: 3.0                # s without an autopilot heartbeat -> link down -> failsafe
    ack_timeout: 0.25                # s before a COMMAND_LONG is sent again
    max_retries: 3                   # resends before giving up on a COMMAND_ACK
    telemetry_rates:                 # 'MESSAGE=Hz' asked for with MAV_CMD_SET_MESSAGE_INTERVAL
      - ATTITUDE_QUATERNION=50
      - LOCAL_POSITION_NED=50
      - ODOMETRY=50
      - SERVO_OUTPUT_RAW=10
      - ACTUATOR_OUTPUT_STATUS=10
      - SYS_STATUS=1
    # Failsafe (release or neutral outputs, per link in the output map) on: stale
    # module_commands, link loss, and a clean stop (SIGINT/SIGTERM, sent before the links close).
    command_timeout: 0.2             # s: older module_commands are stale -> failsafe outputs
    max_output_rate: 200.0           # Hz per link; keep it above the module_commands rate (it stops floods)
    failsafe_repeat_period: 0.5      # s between repeated failsafe messages
    allow_arming: false              # the bridge never arms unless this is true
    odometry_link: ""                # link whose estimate is published on odom ("" = the first)
    # Each link hears and obeys only its autopilot: target_system / target_component of the
    # output map (defaults 1 / 1; component 0 = any component of that system) at one address:
    # the udpout destination, or for udpin the first address it spoke from (then locked until
    # the bridge restarts). Other senders are ignored and counted (foreign_messages,
    # foreign_senders; impostor_messages and WARN when they claim the autopilot's ids).
    # Telemetry beyond these bounds (or not finite, or a quaternion whose norm is off 1 by
    # more than 1 %) is never published on odom: counted, WARN on /diagnostics.
    max_position: 1000.0             # m from the autopilot's local origin
    max_speed: 50.0                  # m/s
    max_angular_rate: 35.0           # rad/s (2000 deg/s)
    loop_rate: 100.0                 # Hz: receive, heartbeat, failsafe checks
    diagnostics_period: 1.0          # s
    world_frame: odom                # ENU (REP-103); odom_ned for NED
    body_frame: base_link            # FLU (REP-103); base_link_frd for FRD
    realtime_priority: 0             # SCHED_FIFO 1-99 for every thread (needs CAP_SYS_NICE); 0 = normal scheduler
