"""Constrained control allocation, FA-CCAP and VT-CCAP (eqs. 10-13): the allocator, its QP
steps and kernels, priority levels, rate limits. Pure numpy/numba.
"""
