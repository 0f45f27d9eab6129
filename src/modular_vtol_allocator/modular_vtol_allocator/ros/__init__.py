"""The ROS 2 shell shared by every node of the suite (node main, callback guard,
diagnostics, message conversion) and the allocator, controller and MAVLink bridge nodes.
"""
