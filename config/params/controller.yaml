# Pose controller gains (modular_vtol_allocator/control/controller.py), ROS 2 parameter-file form.
# Read by controller_node and by `modular-vtol simulate` (control.load_controller_gains).
# Gains are mass- and inertia-normalised: position gains give an acceleration (m/s^2),
# attitude gains an angular acceleration (rad/s^2), so they suit every shipped vehicle.
/**:   # any node name, any namespace (ROS 2 wildcard)
  ros__parameters:
    rate: 200.0                     # Hz, controller and allocator rate (plant steps at 1 kHz)
    mode: auto                      # auto (fa if rank B_FA = 6, else vt) | fa | vt
    position:                       # world NED axes x, y, z
      kp: [2.0, 2.0, 2.0]           # 1/s^2   (natural frequency ~1.4 rad/s)
      ki: [0.8, 0.8, 0.8]           # 1/s^3
      kd: [3.0, 3.0, 3.0]           # 1/s
      integral_limit: [1.0, 1.0, 1.0]   # m/s^2, bound on ki * integral (anti-windup)
    attitude:                       # body FRD axes
      kp: [25.0, 25.0, 25.0]        # 1/s^2   (natural frequency 5 rad/s)
      kd: [10.0, 10.0, 10.0]        # 1/s     (damping ratio 1)
    max_tilt: 0.35                  # rad (20 deg), largest tilt commanded in vt mode
