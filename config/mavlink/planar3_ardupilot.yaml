# planar3 (3 modules x 4 actuators) on ONE ArduPilot board, all 12 outputs driven by
# RC_CHANNELS_OVERRIDE. ArduPilot setup: SERVOn_FUNCTION = RCINn (51 + n - 1) for
# n = 1..12, MAV_GCS_SYSID = the bridge's source_system (255), RC_OVERRIDE_TIME = 3 s
# (the bridge's own failsafe releases the channels much sooner, see mavlink_bridge.yaml).
modules: 3
thrust:
  curve: [0.0, 0.0, 24.0]     # N: T(u) = 24 u^2 (static thrust of one fan, measured on a stand)
  pwm_min: 1100               # us at u = 0 (ESC idle/stop; the neutral value)
  pwm_max: 1900               # us at u = 1
vane:
  angle_range: 0.4            # rad (alpha_bar of the prototype) ...
  pwm_range: 400              # ... moves the servo 400 us from trim
  pwm_trim: 1500              # us at alpha = 0 (the neutral value)
  pwm_min: 1000               # us, hard limits of the servo
  pwm_max: 2000
  direction: 1
links:
  - name: fc
    url: udpin:127.0.0.1:14540          # ArduPilot sends to this port (SERIALn/MAVLink router)
    backend: ardupilot_rc_override
    target_system: 1
    target_component: 1
    failsafe: release                   # hand the channels back to the RC radio
    channels:                           # module -> outputs of [thrust, vane_x, vane_y, vane_z]
      0: [1, 2, 3, 4]
      1: [5, 6, 7, 8]
      2: [9, 10, 11, 12]
    overrides:
      - {module: 1, actuator: vane_y, direction: -1}   # servo mounted mirrored
