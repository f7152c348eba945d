"""The experiment suite of the paper's study (METHOD §6): configuration, metrics and the runner."""

from .config import (CONTROLLERS, ExperimentConfig, SuiteConfig, check_reachable, default_config_path,
                     load_config, parse_config, reachable_band)
from ..simulation.metrics import tracking_metrics, transient_metrics

__all__ = ["CONTROLLERS", "ExperimentConfig", "SuiteConfig", "load_config", "parse_config", "default_config_path",
           "reachable_band", "check_reachable", "tracking_metrics", "transient_metrics", "run_study"]


def __getattr__(name):  # the runner pulls in the controller designs: import it on first use
    if name == "run_study":
        from .runner import run_study

        return run_study
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
