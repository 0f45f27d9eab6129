# planar3 with an absolute fan thrust limit of 16 N (assumed: the paper gives none),
# so that payload uses up thrust: it carries at most 3 x 16 / g - 4.5 = 0.39 kg.
name: planar3_max_thrust
module:                    # the prototype of Section V-A
  mass: 1.5                # kg
  thrust_range: 1.2        # T_bar, N: |T - T_hov| <= T_bar
  vane_limit: 0.4          # alpha_bar, rad
  k_lift: 0.204            # kL, 1/rad
  k_lift_yaw: 0.082        # kL', m/rad
  cop_offset: 0.1          # d, m: the paper gives none; 0.1 m assumed (docs/model.md)
  inertia: [0.03, 0.03, 0.02]   # kg m^2 about the module centre of mass (assumed)
  diameter: 0.4            # m, shroud outer diameter (assumed)
  max_thrust: 16.0         # N, absolute fan thrust limit (assumed)
modules:
  - {psi: 0.0, r: 0.7, h: 0.0}
  - {psi: -2.0943951023931953, r: 0.7, h: 0.0}
  - {psi: 2.0943951023931953, r: 0.7, h: 0.0}
