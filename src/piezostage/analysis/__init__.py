"""Frequency-domain analysis: linearisation to python-control, FRF estimation, loop margins, notches."""

from .linearize import LinearPlant, linearize, zoh_discretize

__all__ = ["LinearPlant", "linearize", "zoh_discretize"]
