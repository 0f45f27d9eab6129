# Two modules side by side, r = 0.7 m, psi = 0 and pi (eq. 17, Figures 1 and 5).
name: planar2
module:                    # the prototype of Section V-A
  mass: 1.5                # kg
  thrust_range: 1.2        # T_bar, N: |T - T_hov| <= T_bar
  vane_limit: 0.4          # alpha_bar, rad
  k_lift: 0.204            # kL, 1/rad
  k_lift_yaw: 0.082        # kL', m/rad
  cop_offset: 0.1          # d, m: the paper gives none; 0.1 m assumed (docs/model.md)
  inertia: [0.03, 0.03, 0.02]   # kg m^2 about the module centre of mass (assumed)
  diameter: 0.4            # m, shroud outer diameter (assumed)
modules:
  - {psi: 0.0, r: 0.7, h: 0.0}
  - {psi: 3.141592653589793, r: 0.7, h: 0.0}
