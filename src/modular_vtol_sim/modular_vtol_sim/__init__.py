"""Simulator, bag tools, graph runner and the ``modular-vtol`` command line."""
