# Two modules stacked on one axis, h = +/-0.7 m (eq. 16, Figures 2(b) and 4).
name: stacked2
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
  - {psi: 0.0, r: 0.0, h: 0.7}     # upper module (h > 0 is above the centre of mass)
  - {psi: 0.0, r: 0.0, h: -0.7}    # lower module
