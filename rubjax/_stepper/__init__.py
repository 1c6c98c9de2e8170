"""Steppers: one step of a model on the lane layout (the lane engine's plug-ins)."""
