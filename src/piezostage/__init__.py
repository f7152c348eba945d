"""piezostage: identification, adaptive integral sliding-mode control and fast sampled-data
simulation of piezo-driven nanopositioning stages.

Units are SI everywhere in the Python API (m, s, N, V); the CLI and reports show um and per mille.

The public names below load on first use (``piezostage._lazy``): ``import piezostage`` costs no numba,
scipy or matplotlib; ``ps.simulate`` or ``ps.deploy.export_c`` import what they need when touched.
"""

from ._jitcache import drop_stale_kernel_caches as _drop_stale_kernel_caches

_drop_stale_kernel_caches()  # before any kernel is loaded from numba's cache

from ._lazy import attach as _attach  # noqa: E402

__getattr__, __dir__, __all__ = _attach(__name__, {
    "._version": ("__version__",),
    ".models": ("StageParams", "Stage", "Realism", "Mismatch", "digital_twin"),
    ".signals": ("Signal", "Sines", "Constant", "Chirp", "Step", "Triangle", "paper_sine", "paper_multi", "sine_reference",
                 "multi_reference", "transient_reference", "multisine", "raster_reference"),
    ".simulation": ("simulate", "simulate_batch", "SimulationResult", "BatchResult"),
    ".controllers": ("Controller", "KernelController", "OpenLoop", "PID", "PIDGains", "AISMC", "AISMCGains",
                     "lqr_gains", "fixed_time_gain_table", "design_pid", "design_smc",
                     "SMC", "SMCGains", "SMCPI", "SMCPIGains", "load_controller", "save_controller", "RepetitiveParams",
                     "with_repetitive"),
    ".tuning": ("design_aismc", "design_smc_pi"),
    ".identification": ("HFMEstimator", "BoucWenEstimator", "PrandtlIshlinskiiEstimator", "LinearEstimator",
                        "estimator", "IdentifiedModel", "load_model", "load_record"),
    ".errors": ("PiezostageError", "ParameterError", "DataError", "SimulationError", "DesignError",
                "IdentificationError", "ConfigError"),
}, submodules=("models", "signals", "simulation", "controllers", "identification", "observers", "analysis", "deploy",
               "scale", "experiments", "reports", "testing", "learning", "tuning"))
_lazy_getattr = __getattr__


def __getattr__(name: str):
    if name in ("seed_sine", "seed_multi"):  # deprecated names of paper_sine / paper_multi (they warn when called)
        from .signals import library

        return getattr(library, name)
    return _lazy_getattr(name)
