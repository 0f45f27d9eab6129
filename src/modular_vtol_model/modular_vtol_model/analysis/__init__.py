"""What a vehicle can do: attainable sets (eq. 14), hover feasibility (eqs. 21-24),
failures, geometry design, the structural summary.
"""
