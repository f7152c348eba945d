"""Model selection by validation: the candidate that best predicts data it was not fitted on.

:func:`select_model` fits every candidate (a family and its options: creep or not, what drives
the creep) on a training part and scores its free-run simulation on data held out of the fit:

* with a second record (``validation=(u_val, y_val)``): fitted on the whole first record,
  scored on the second (simulated as in fitting: from rest or in periodic steady state);
* otherwise: fitted on the first ``1 - holdout`` of the record (cut at a whole input period when
  the input repeats), the whole record simulated as in fitting, and only the held-out last part
  scored: the prediction has to carry on in time, past the data it saw (creep, drift).

The candidate with the lowest validation RMSE is refitted on the whole record (the training and
held-out parts; the validation record stays out) and returned; every candidate's validation error
is reported in ``selection_`` and in the model's provenance (``selection``).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .._validation import finite_array, real
from ..errors import IdentificationError, ParameterError
from ._registry import FAMILIES, family_class
from .analysis import detect_period, fit_metrics
from .model import evaluate_model

__all__ = ["select_model", "default_candidates", "candidate_label"]


def default_candidates(u=None) -> list[tuple[str, dict]]:
    """every family without creep, and each family whose fit optimises its residual with the creep
    gains projected out (all but prandtl-ishlinskii, whose operator weights are a bounded linear
    fit of their own) also with a logarithmic creep driven by the input and with three creep lags
    driven by its displacement; and, when the input ``u`` spans more than one rate
    (:func:`~.prandtl_ishlinskii.spans_rates`), the rate-dependent prandtl-ishlinskii"""
    from .prandtl_ishlinskii import spans_rates

    out = []
    for fam in FAMILIES:
        out.append((fam, {}))
        if fam == "prandtl-ishlinskii" and u is not None and spans_rates(u):
            out.append((fam, {"rate_dependent": True}))
        if fam != "prandtl-ishlinskii":
            out.append((fam, {"creep": "log", "creep_drive": "input"}))
            out.append((fam, {"creep": 3, "creep_drive": "displacement"}))
    return out


def candidate_label(family: str, options: dict) -> str:
    """a short name: the family and its non-default options (creep, input-side plays)"""
    c = options.get("creep", 0)
    name = f"rate-dependent {family}" if options.get("rate_dependent") else family
    if options.get("input_hysteresis") == "play":
        name = f"input plays ({options.get('n_play', 6)}) + {family}"
    if not c:
        return name
    what = "log creep" if c == "log" else f"{c} creep lags"
    return f"{name} + {what} ({options.get('creep_drive', 'displacement')})"


def _holdout_cut(u, holdout: float) -> int:
    n = u.size
    cut = int(round(n * (1.0 - holdout)))
    period = detect_period(u)
    if period is not None and cut >= 2 * period:
        cut = (cut // period) * period
    return cut


def select_model(u, y, *, dt: float, candidates=None, validation=None, holdout: float = 0.3, progress=None,
                 **options):
    """the estimator (fitted on the whole record) of the candidate with the lowest validation RMSE,
    its ``selection_`` attribute the table of every candidate (list of dicts: ``label``, ``family``,
    ``options``, ``validation_rmse`` [m], ``validation_nrmse``, ``fit_rmse`` [m], ``fit_s`` [s] or
    ``error``). ``candidates``: list of (family, options) (default :func:`default_candidates`);
    ``options``: passed to every estimator (``input_unit``, ``dynamics``, ``seed``, ...).

    ``u``, ``y``: the record; ``dt`` [s]; ``holdout``: the held-out share at the end of the record (no
    second record); ``progress``: a callback.
    """
    u = np.ascontiguousarray(finite_array("u", u, ndim=1))
    y = np.ascontiguousarray(finite_array("y", y, ndim=1))
    dt = real("dt", dt, positive=True)
    if u.shape != y.shape:
        raise ParameterError(f"u and y must have the same length, got {u.size} and {y.size}")
    holdout = real("holdout", holdout, low=0.05, high=0.5)
    cands = default_candidates(u) if candidates is None else list(candidates)
    if not cands:
        raise ParameterError("candidates is empty")
    for fam, _ in cands:
        family_class(fam)  # a clear error for an unknown family
    if options.get("dynamics") == "full":
        cands = [(f, o) for f, o in cands if family_class(f).supports_full]
    if validation is not None:
        uv, yv = (np.ascontiguousarray(finite_array(n, a, ndim=1)) for n, a in zip(("u_val", "y_val"), validation))
        if uv.shape != yv.shape:
            raise ParameterError(f"the validation record's u and y must have the same length, got {uv.size} and "
                                 f"{yv.size}")
        u_fit, y_fit, how = u, y, "second record"
    else:
        cut = _holdout_cut(u, holdout)
        u_fit, y_fit = u[:cut], y[:cut]
        how = f"held-out last {u.size - cut} of {u.size} samples"
    rows = []
    for i, (fam, opts) in enumerate(cands):
        label = candidate_label(fam, opts)
        if progress is not None:
            progress(i / (len(cands) + 1), f"candidate {label}")
        row = {"label": label, "family": fam, "options": dict(opts)}
        t0 = time.perf_counter()
        try:
            est = family_class(fam)(**{**options, **opts}).fit(u_fit, y_fit, dt=dt)
            row["fit_s"] = time.perf_counter() - t0
            row["fit_rmse"] = est.metrics_["estimation"]["rmse"]
            if validation is not None:
                mv, _ = evaluate_model(est.model_, uv, yv, dt=dt)
            else:
                mf, yp = evaluate_model(est.model_, u, y, dt=dt)
                c = max(cut, mf["skipped_startup_samples"])
                mv = fit_metrics(y[c:], yp[c:])
            row["validation_rmse"] = float(mv["rmse"])
            row["validation_nrmse"] = float(mv["nrmse"])
            if not np.isfinite(row["validation_rmse"]):
                raise IdentificationError("non-finite validation error")
        except (IdentificationError, ParameterError, ValueError, FloatingPointError) as exc:
            row["error"] = str(exc).splitlines()[0]
            row.setdefault("fit_s", time.perf_counter() - t0)
        rows.append(row)
    ok = [r for r in rows if "validation_rmse" in r]
    if not ok:
        raise IdentificationError("no candidate could be fitted: " + "; ".join(f"{r['label']}: {r['error']}"
                                                                                for r in rows))
    best = min(ok, key=lambda r: r["validation_rmse"])
    for r in rows:
        r["selected"] = r is best
    if progress is not None:
        progress(len(cands) / (len(cands) + 1), f"refit {best['label']} on the whole record")
    est = family_class(best["family"])(**{**options, **best["options"]}).fit(u, y, dt=dt)
    table = [{k: v for k, v in r.items()} for r in rows]
    sel = {"method": f"validation by free-run simulation ({how}); the lowest validation RMSE selected, then "
                     "refitted on the whole record", "selected": best["label"], "candidates": table}
    est.model_ = dataclasses.replace(est.model_, provenance={**est.model_.provenance, "selection": sel})
    est.selection_ = table
    if progress is not None:
        progress(1.0, "done")
    return est
