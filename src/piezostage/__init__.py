"""piezostage: identification, adaptive integral sliding-mode control and fast sampled-data
simulation of piezo-driven nanopositioning stages.

Units are SI everywhere in the Python API (m, s, N, V); the CLI and reports show um and per mille.
"""

from ._jitcache import drop_stale_kernel_caches as _drop_stale_kernel_caches

_drop_stale_kernel_caches()  # before any kernel is loaded from numba's cache


from .controllers import (AISMC, PID, SMC, SMCPI, AISMCGains, Controller, KernelController, OpenLoop, PIDGains,
                          SMCGains, SMCPIGains, design_aismc, design_pid, design_smc, design_smc_pi,
                          fixed_time_gain_table, load_controller, lqr_gains, save_controller)
from .errors import (ConfigError, DataError, DesignError, IdentificationError, ParameterError,
                     PiezostageError, SimulationError)
from .identification import (BoucWenEstimator, HFMEstimator, IdentifiedModel, LinearEstimator,
                             PrandtlIshlinskiiEstimator, estimator, load_model, load_record)
from .models import Mismatch, Realism, Stage, StageParams, digital_twin
from .signals import (Chirp, Constant, Signal, Sines, Step, Triangle, multi_reference, multisine, raster_reference,
                      seed_multi, seed_sine, sine_reference, transient_reference)
from .simulation import BatchResult, SimulationResult, simulate, simulate_batch

from ._version import __version__  # noqa: E402

#: sub-packages loaded on first use (``ps.deploy.export_c``, ``ps.scale.monte_carlo``), so that they
#: cost nothing at import: deployment, scale-out and frequency-domain analysis are not every session's business
_LAZY_SUBPACKAGES = ("deploy", "scale", "analysis")


def __getattr__(name):
    if name in _LAZY_SUBPACKAGES:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'piezostage' has no attribute {name!r}")

__all__ = [
    "__version__",
    # models
    "StageParams", "Stage", "Realism", "Mismatch", "digital_twin",
    # signals
    "Signal", "Sines", "Constant", "Chirp", "Step", "Triangle", "seed_sine", "seed_multi", "sine_reference",
    "multi_reference", "transient_reference", "multisine", "raster_reference",
    # simulation
    "simulate", "simulate_batch", "SimulationResult", "BatchResult",
    # controllers
    "Controller", "KernelController", "OpenLoop", "PID", "PIDGains", "AISMC", "AISMCGains", "design_aismc",
    "lqr_gains", "fixed_time_gain_table", "design_pid", "design_smc", "design_smc_pi", "SMC", "SMCGains", "SMCPI",
    "SMCPIGains", "load_controller", "save_controller",
    # identification
    "HFMEstimator", "BoucWenEstimator", "PrandtlIshlinskiiEstimator", "LinearEstimator", "estimator",
    "IdentifiedModel", "load_model", "load_record",
    # errors
    "PiezostageError", "ParameterError", "DataError", "SimulationError", "DesignError", "IdentificationError",
    "ConfigError",
]
