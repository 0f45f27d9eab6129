# planar3 (3 modules x 4 actuators) with one PX4 >= 1.14 board per module, each driven by
# MAV_CMD_DO_SET_ACTUATOR: on every board configure outputs 1-4 as "Peripheral via
# Actuator Set 1-4" with PWM min/max equal to pwm_min/pwm_max below (PX4 maps -1..1 onto
# them). Each board has its own MAV_SYS_ID (1, 2, 3) and sends MAVLink to its own port.
modules: 3
thrust:
  curve: [0.0, 0.0, 24.0]     # N: T(u) = 24 u^2
  pwm_min: 1100               # us at u = 0 (the neutral value)
  pwm_max: 1900               # us at u = 1
vane:
  angle_range: 0.4            # rad -> pwm_range from trim
  pwm_range: 400              # us
  pwm_trim: 1500              # us at alpha = 0
  pwm_min: 1000               # us: PX4 output PWM_MIN / PWM_MAX for the vane outputs
  pwm_max: 2000
  direction: 1
links:
  - name: module0
    url: udpin:127.0.0.1:14541
    backend: px4_set_actuator
    target_system: 1
    target_component: 1
    failsafe: neutral
    channels:
      0: [1, 2, 3, 4]         # Actuator Set 1..4
  - name: module1
    url: udpin:127.0.0.1:14542
    backend: px4_set_actuator
    target_system: 2
    target_component: 1
    failsafe: neutral
    channels:
      1: [1, 2, 3, 4]
  - name: module2
    url: udpin:127.0.0.1:14543
    backend: px4_set_actuator
    target_system: 3
    target_component: 1
    failsafe: neutral
    channels:
      2: [1, 2, 3, 4]
