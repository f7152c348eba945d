"""Identification: fit the stage and its hysteresis to measured records, and predict.

Estimators (scikit-learn style: ``fit(u, y, *, dt) -> self``, ``params_``, ``model_``,
``predict(u)`` = free-run simulation, ``score(u, y)`` = fit %):

* :class:`HFMEstimator` - the paper's hysteresis-friction model, Eq. (6) -> StageParams;
* :class:`BoucWenEstimator` - Bouc-Wen oscillator (force or voltage input);
* :class:`PrandtlIshlinskiiEstimator` - play-operator hysteresis (quasi-static);
* :class:`LinearEstimator` - a linear gain (quasi-static) or mass-spring-damper (full).

:func:`estimator` builds one by family name; :func:`load_record` reads CSV/NPZ/MAT/PI recorder
files; :class:`IdentifiedModel` is the result (``save`` / :func:`load_model`, JSON).
"""

from .base import (DYNAMICS, FAMILIES, Estimator, IdentifiedModel, detect_period, estimate_noise, fit_metrics,
                   load_model, resolve_dynamics)
from .bouc_wen import BoucWenEstimator
from .data import INPUT_UNITS, OUTPUT_UNITS, Record, load_record, read_table
from .hfm import HFMEstimator
from .linear import LinearEstimator
from .prandtl_ishlinskii import PrandtlIshlinskiiEstimator
from .upsample import upsample

ESTIMATORS = {"hfm": HFMEstimator, "bouc-wen": BoucWenEstimator, "prandtl-ishlinskii": PrandtlIshlinskiiEstimator,
              "linear": LinearEstimator}


def estimator(family: str, **options) -> Estimator:
    """the estimator of model ``family`` ("hfm", "bouc-wen", "prandtl-ishlinskii", "linear")"""
    from ..errors import ParameterError

    if family not in ESTIMATORS:
        raise ParameterError(f"unknown model family {family!r}; known: {', '.join(FAMILIES)}")
    return ESTIMATORS[family](**options)


__all__ = ["Estimator", "IdentifiedModel", "HFMEstimator", "BoucWenEstimator", "PrandtlIshlinskiiEstimator",
           "LinearEstimator", "ESTIMATORS", "estimator", "load_model", "load_record", "read_table", "Record",
           "fit_metrics", "detect_period", "estimate_noise", "resolve_dynamics", "upsample", "FAMILIES", "DYNAMICS",
           "INPUT_UNITS", "OUTPUT_UNITS"]
