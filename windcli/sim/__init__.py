"""Simulation: synthetic flights and the log writers that record them."""
