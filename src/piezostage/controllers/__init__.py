"""Controllers: the protocol, compiled kernels, designs."""

from .aismc import AISMC, AISMCGains
from .base import Controller, KernelBundle, KernelController
from .design import design_aismc
from .lqr import fixed_time_gain_table, lqr_gains
from .openloop import OpenLoop
from .pid import PID, PIDGains

__all__ = ["Controller", "KernelBundle", "KernelController", "OpenLoop", "PID", "PIDGains", "AISMC", "AISMCGains",
           "design_aismc", "lqr_gains", "fixed_time_gain_table"]
