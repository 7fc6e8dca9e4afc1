"""Simulation: records packed from brushes, the schedule of steps, the device clock, the simulator
and ``displacement``."""
