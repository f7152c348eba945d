"""Sampled-data simulation: a compiled fused loop of plant (RK4 under ZOH) and controller kernel."""

from .engine import DEFAULT_FS, DEFAULT_SUBSTEPS, FS_RANGE, simulate, simulate_batch
from .results import BatchResult, SimulationResult

__all__ = ["simulate", "simulate_batch", "SimulationResult", "BatchResult", "FS_RANGE", "DEFAULT_FS", "DEFAULT_SUBSTEPS"]
