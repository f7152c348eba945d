"""Identification: fit the stage and its hysteresis to measured records, and predict.

Estimators (scikit-learn style: ``fit(u, y, *, dt) -> self``, ``params_``, ``model_``,
``predict(u)`` = free-run simulation, ``score(u, y)`` = fit %):

* :class:`HFMEstimator` - the paper's hysteresis-friction model, Eq. (6) -> StageParams;
* :class:`BoucWenEstimator` - Bouc-Wen oscillator (force or voltage input);
* :class:`PrandtlIshlinskiiEstimator` - play-operator hysteresis (quasi-static);
* :class:`LinearEstimator` - a linear gain (quasi-static) or mass-spring-damper (full).

:func:`estimator` builds one by family name; :func:`load_record` reads CSV/NPZ/MAT/PI recorder
files; :class:`IdentifiedModel` is the result (``save`` / :func:`load_model`, JSON),
:func:`evaluate_model` scores a model on a record as fitting does.

Layout: ``base.py`` the estimator interface, one module per family (``hfm``, ``bouc_wen``,
``prandtl_ishlinskii``, ``linear``), and the shared pieces each in its own module: ``analysis``
(record analysis), ``delay`` (dead time), ``upsample`` (resampling), ``problem`` (the fitting
problem), ``optimise`` (multi-start least squares), ``model`` (IdentifiedModel and its JSON),
``_simulate`` (open-loop simulators shared by families), ``creep`` (creep lags, fitted linearly),
``select`` (:func:`select_model`: the candidate that predicts held-out data best), ``_registry`` (family name -> class),
``_kernels`` (compiled).
"""

from ..errors import ParameterError
from ._registry import FAMILIES, family_class
from .analysis import DYNAMICS, detect_period, estimate_noise, fit_metrics, resolve_dynamics
from .base import Estimator
from .data import INPUT_UNITS, OUTPUT_UNITS, Record, load_record, read_table
from .model import IdentifiedModel, evaluate_model, load_model
from .upsample import upsample
from .select import select_model

# the families (each registers its estimator class with ._registry when imported)
from .bouc_wen import BoucWenEstimator
from .hfm import HFMEstimator
from .linear import LinearEstimator
from .prandtl_ishlinskii import PrandtlIshlinskiiEstimator, RateDependentPI, spans_rates

#: family name -> estimator class
ESTIMATORS = {f: family_class(f) for f in FAMILIES}


def estimator(family: str, **options) -> Estimator:
    """the estimator of model ``family`` ("hfm", "bouc-wen", "prandtl-ishlinskii", "linear")"""
    if family not in ESTIMATORS:
        raise ParameterError(f"unknown model family {family!r}; known: {', '.join(FAMILIES)}")
    return ESTIMATORS[family](**options)


__all__ = ["Estimator", "IdentifiedModel", "HFMEstimator", "BoucWenEstimator", "PrandtlIshlinskiiEstimator",
           "LinearEstimator", "ESTIMATORS", "estimator", "load_model", "load_record", "read_table", "Record",
           "fit_metrics", "evaluate_model", "detect_period", "estimate_noise", "resolve_dynamics", "upsample", "FAMILIES", "DYNAMICS", "select_model",
           "INPUT_UNITS", "OUTPUT_UNITS", "RateDependentPI", "spans_rates"]
