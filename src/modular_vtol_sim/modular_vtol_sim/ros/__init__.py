"""The ROS 2 nodes of the simulator side (sim, recorder, player, MAVLink vehicle) and the
graph runner.
"""
