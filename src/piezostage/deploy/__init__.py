"""Deployment: the controller as exported C code, or in a real-time loop against hardware.

* :func:`export_c` writes a self-contained C99 pair (``name.h`` / ``name.c``) that reproduces the
  numba kernel of any registered controller family (AISMC, PID, SMC, SMC-PI, ...), translated from
  the kernel's own Python source; :func:`load_c` compiles and loads it with ctypes (verification,
  timing).
* :class:`RealTimeLoop` paces read -> controller.step -> write against ``time.perf_counter`` for a
  :class:`StageInterface` (hardware, or :class:`TwinInterface`, the digital twin stepped one control
  period per write), records timing and stops safely on :class:`SafetyLimits`; :func:`measure_loop` measures
  a controller's loop through it (the experiment and its estimate: :mod:`piezostage.analysis.measure`).
* :mod:`~piezostage.deploy.pi` drives PI controllers through PIPython (trials on the wave generator
  and data recorder); :mod:`~piezostage.deploy.gcs` is a virtual GCS controller backed by the twin
  (``piezostage serve-gcs``). Both load on first use (``ps.deploy.pi``, ``ps.deploy.gcs``).
* :mod:`~piezostage.deploy.fmu` builds FMI 2.0 co-simulation FMUs of a controller and of the plant, and
  checks them with FMPy (``ps.deploy.fmu``, loaded on first use).
"""

from .base import (
           DeployError,
           InterfaceBase,
           SafetyLimits,
           SafetyStopError,
           StageInterface,
)
from .c_build import CController, find_compiler, load_c
from .c_export import CExport, KernelTranslationError, c_source, export_c
from .loop import LoopResult, RealTimeLoop, load_recording, pacing_stats
from .twin import TwinInterface

__all__ = ["export_c", "c_source", "CExport", "EXPORTABLE_KINDS", "KernelTranslationError", "load_c", "find_compiler", "CController",
           "StageInterface", "InterfaceBase", "SafetyLimits", "DeployError", "SafetyStopError", "RealTimeLoop",
           "LoopResult", "load_recording", "pacing_stats", "TwinInterface", "measure_loop"]

_LAZY = ("pi", "gcs", "fmu")


def __getattr__(name):
    """``ps.deploy.pi`` / ``ps.deploy.gcs`` / ``ps.deploy.fmu`` load on first use, as does ``measure_loop`` (it imports
    piezostage.analysis); ``EXPORTABLE_KINDS`` is live (every registered controller family is exportable)"""
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    if name == "measure_loop":
        from .measure import measure_loop

        return measure_loop
    if name == "EXPORTABLE_KINDS":
        from ..controllers import registry

        return registry.names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
