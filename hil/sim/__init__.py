"""Offline work: the co-simulation runner, sweeps over a grid, the trade-off sweep, replay."""
