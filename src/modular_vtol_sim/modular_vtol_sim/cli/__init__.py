"""The modular-vtol command line: subcommands, plots, progress output."""
