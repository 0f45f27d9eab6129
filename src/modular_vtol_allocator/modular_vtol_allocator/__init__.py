"""Constrained control allocation, pose control and the MAVLink bridge."""
