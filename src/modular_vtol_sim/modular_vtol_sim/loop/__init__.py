"""The closed loop in one process (plant, controller, allocator), seeded sweeps, and flight
metrics.
"""
