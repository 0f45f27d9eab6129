"""The pose controller (pure): gains, setpoints, the control law that produces wrench setpoints."""
