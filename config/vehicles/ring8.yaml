# Eight prototype modules on a ring, r = 0.7 m (the ring of eq. 18 with N = 8), with the
# thrust range widened to T_bar = 6 N. It exists for config/scenarios/reconfigure.yaml:
# the failure analysis (modular-vtol analyze --failures, thrust_lost) finds no formation
# of prototype modules (T_bar = 1.2 N) that keeps hovering after one fan stops, because
# the fans left cannot make up the lost thrust; this one does, with a 0.5 kg payload too.
# The same vehicle as the estimation tests' ring (generate.ring(PROTOTYPE_MODULE with
# thrust_range 6, 8, 0.7)).
name: ring8
module:                    # the prototype of Section V-A, thrust range widened
  mass: 1.5                # kg
  thrust_range: 6.0        # T_bar, N: |T - T_hov| <= T_bar (the prototype's is 1.2 N)
  vane_limit: 0.4          # alpha_bar, rad
  k_lift: 0.204            # kL, 1/rad
  k_lift_yaw: 0.082        # kL', m/rad
  cop_offset: 0.1          # d, m: the paper gives none; 0.1 m assumed (docs/model.md)
  inertia: [0.03, 0.03, 0.02]   # kg m^2 about the module centre of mass (assumed)
  diameter: 0.4            # m, shroud outer diameter (assumed)
modules:                   # psi_i = 2 pi i / 8
  - {psi: 0.0, r: 0.7, h: 0.0}
  - {psi: 0.7853981633974483, r: 0.7, h: 0.0}
  - {psi: 1.5707963267948966, r: 0.7, h: 0.0}
  - {psi: 2.356194490192345, r: 0.7, h: 0.0}
  - {psi: 3.141592653589793, r: 0.7, h: 0.0}
  - {psi: 3.9269908169872414, r: 0.7, h: 0.0}
  - {psi: 4.71238898038469, r: 0.7, h: 0.0}
  - {psi: 5.497787143782138, r: 0.7, h: 0.0}
