"""Periodic orbits and what they do: shooting, lane shooting, continuation, basins."""
