"""Online estimation from odometry and the module commands (pure numpy, no rclpy).

* :mod:`.motion`: both sides of eq. (9) from consecutive odometry samples (finite
  differences, the first-order filter both estimators apply to every signal alike).
* :mod:`.payload`: an added point-mass payload, its mass and its offset from the nominal
  centre of mass, by exponentially weighted least squares on the force and torque
  balance of eq. (9), with the re-check of Assumptions 1-2 (eqs. 15, 20).
* :mod:`.actuators`: what the fans and vanes make of the commands over a sample (input
  box of eq. 4, thrust lag, vane rate limit, held inputs), for the detector's residual.
* :mod:`.command_pairing`: the unstamped ``module_commands`` stamped by the allocator's
  ``achieved_wrench`` they match, and handed out with the odometry sample they act on.
* :mod:`.failure_detection`: a stopped fan or a stuck actuator from the residual between
  the commanded wrench ``B_FA w(u_cmd)`` (eqs. 2, 10) and the wrench the motion shows,
  isolated by the residual's direction among the columns of B_FA, with a CUSUM
  persistence test.
"""
