"""Subcommands of ``modular-vtol``, one module each.

A command module defines ``register(subparsers)``, which adds its parser and sets
``handler`` to a function ``(args) -> int``. Modules are imported on every start, so
their top level imports only light modules; heavy ones (rclpy, matplotlib) are
imported inside the handler.
"""
