"""The vehicle model: one module (eqs. 1-4), the formation (Definition 1, eqs. 5-8),
effectiveness matrices, frames, state, and the one vehicle-file loader.
"""
