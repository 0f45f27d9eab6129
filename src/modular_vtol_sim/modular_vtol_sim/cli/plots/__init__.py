"""Figures of the command line (matplotlib, Agg backend); imported only inside handlers."""
