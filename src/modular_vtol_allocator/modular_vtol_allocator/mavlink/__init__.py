"""MAVLink bridge to ducted-fan autopilots (pure core, no rclpy).

* :mod:`.output_map`: YAML output maps (actuator -> autopilot output, thrust curve, servo trims).
* :mod:`.backends`: ``ardupilot_rc_override``, ``ardupilot_set_servo``, ``px4_set_actuator``,
  ``px4_legacy_actuator_control`` -> pymavlink messages.
* :mod:`.transport`, :mod:`.link`: UDP/TCP/serial links, heartbeat, liveness, message
  intervals, COMMAND_ACK retries, malformed/foreign packet filtering; each link locked
  onto its autopilot's ids and address.
* :mod:`.telemetry`: ODOMETRY / ATTITUDE_QUATERNION + LOCAL_POSITION_NED -> RigidBodyState
  (NED/FRD); non-finite or implausible states rejected.
* :mod:`.bridge`: the whole core with the staleness/failsafe state machine and the
  failsafe on shutdown.
* ``bridge_node.py``: the ROS 2 node ``mavlink_bridge``.
"""
