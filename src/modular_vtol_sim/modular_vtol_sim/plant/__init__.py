"""The simulated vehicle: the SE(3) dynamics of eq. (9), actuators, disturbances,
scenarios, and the vehicle as a MAVLink endpoint. Pure numpy/numba.
"""
