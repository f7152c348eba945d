"""Controllers: the protocol, compiled kernels, rule designs (the designs that simulate: :mod:`piezostage.tuning`)."""

from .aismc import AISMC, AISMCGains
from .base import Controller, KernelBundle, KernelController
from .baselines import design_pid, design_smc, design_smc_pi
from .design import design_aismc_rules
from .layout import Layout
from .lqr import fixed_time_gain_table, lqr_gains
from .openloop import OpenLoop
from .pid import PID, PIDGains
from .registry import ControllerFamily, family, family_of, register
from .repetitive import RepetitiveParams, with_repetitive
from .serialization import load_controller, load_gains, save_controller
from .smc import SMC, SMCPI, SMCGains, SMCPIGains

__all__ = ["Controller", "KernelBundle", "KernelController", "OpenLoop", "PID", "PIDGains", "AISMC", "AISMCGains",
           "design_aismc_rules", "lqr_gains", "fixed_time_gain_table", "design_pid", "design_smc", "design_smc_pi", "SMC",
           "SMCGains", "SMCPI", "SMCPIGains", "load_controller", "save_controller", "load_gains", "ControllerFamily",
           "Layout", "register", "family", "family_of", "RepetitiveParams", "with_repetitive"]

from . import families as _families  # noqa: E402,F401  (registers the built-in families)
