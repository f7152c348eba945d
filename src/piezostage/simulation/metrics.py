"""Tracking metrics of METHOD §6.2 and the transient figures of §6.1.

Over the evaluation window W (the samples with t >= t_start) and its reference range
R_W = max_W x_d - min_W x_d::

    e_max = max_W |x - x_d| / R_W * 1000  [per mille],   e_rms = sqrt(mean_W (x - x_d)^2) / R_W * 1000

together with the absolute values [nm], the same on the measured y, the control smoothness
(population std of the voltage increments u_{k+1} - u_k and the total variation sum |u_{k+1} - u_k|
over W, in V), the mean and final adaptive gain K_hat [m/s^2] and the time the voltage sits at a
limit [s]. Inputs are SI (s, m, V); the returned dict holds plain floats (or None) ready for JSON.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import finite_array, real
from ..errors import ParameterError

__all__ = ["tracking_metrics", "transient_metrics", "contact_metrics", "TRANSIENT_TIMES", "SETTLING_BAND"]

#: times after the start at which the transient test reports |e| [s]
TRANSIENT_TIMES = (1e-3, 2e-3, 3e-3, 5e-3)
#: settling band of the transient test [m]
SETTLING_BAND = 100e-9
#: horizon over which the transient control effort is measured [s]
EFFORT_HORIZON = 10e-3


def _vec(name, v, n=None):
    a = finite_array(name, v, ndim=1)
    if n is not None and a.shape[0] != n:
        raise ParameterError(f"{name} must have {n} samples like t, got {a.shape[0]}")
    return a


def error_stats(e: np.ndarray, span: float) -> dict:
    """RMS and largest |e| of a tracking error ``e`` [m]: in per mille of the reference range ``span``
    [m] (NaN when ``span`` is not positive) and in nm"""
    return error_stats_of(math.sqrt(float(np.mean(e * e))), float(np.max(np.abs(e))), span)


def error_stats_of(rms: float, mx: float, span: float) -> dict:
    """:func:`error_stats` from the RMS and largest |e| [m] (e.g. streamed by ``simulate_batch(record="metrics")``)"""
    per_mille = (lambda v: v / span * 1e3) if span > 0 else (lambda v: float("nan"))
    return {"e_rms_permille": per_mille(rms), "e_max_permille": per_mille(mx), "e_rms_nm": rms * 1e9,
            "e_max_nm": mx * 1e9}


def tracking_metrics(t, r, x, y, u, *, t_start: float, k_hat=None, u_min: float = 0.0, u_max: float = 7.5,
                     sat_tol: float = 1e-4, t_control: float = 0.0) -> dict:
    """METHOD §6.2 metrics of one run on one axis.

    ``t`` (n,) sample times [s]; ``r`` reference, ``x`` true displacement, ``y`` measured displacement
    (n,) [m]; ``u`` applied voltage (n,) [V]; ``t_start`` start of the evaluation window [s];
    ``k_hat`` (n,) adaptive gain [m/s^2] or None; a voltage within ``sat_tol`` [V] of ``u_min`` or
    ``u_max`` counts as saturated from ``t_control`` [s] on (the first sample the controller's
    output reaches the plant: before it the input chain holds its initial voltage).
    """
    t = _vec("t", t)
    n = t.shape[0]
    r, x, y, u = (_vec(nm, v, n) for nm, v in (("r", r), ("x", x), ("y", y), ("u", u)))
    t_start = real("t_start", t_start)
    w = t >= t_start - 1e-12
    if int(w.sum()) < 2:
        raise ParameterError(f"the evaluation window t >= {t_start:g} s holds {int(w.sum())} sample(s); need at least 2")
    rw = r[w]
    span = float(rw.max() - rw.min())
    if not span > 0:
        raise ParameterError("the reference is constant over the evaluation window: its range is 0, so per mille "
                             "errors are undefined")
    dt = float(np.median(np.diff(t))) if n > 1 else 0.0
    out = {"range_um": span * 1e6, "window_s": float(w.sum()) * dt}
    for suffix, sig in (("", x), ("_measured", y)):
        out.update({k + suffix: v for k, v in error_stats(sig[w] - rw, span).items()})
    du = np.diff(u[w])
    out["du_std_mV"] = float(np.std(du)) * 1e3
    out["u_tv_V"] = float(np.sum(np.abs(du)))
    out["u_mean_V"] = float(np.mean(u[w]))
    sat = ((u <= u_min + sat_tol) | (u >= u_max - sat_tol)) & (t >= t_control - 1e-12)
    out["saturation_s"] = float(sat.sum()) * dt
    out["saturation_window_s"] = float(sat[w].sum()) * dt
    if k_hat is None:
        out["k_hat_mean"] = None
        out["k_hat_final"] = None
    else:
        k = _vec("k_hat", k_hat, n)
        out["k_hat_mean"] = float(np.mean(k[w]))
        out["k_hat_final"] = float(k[-1])
    return out


def transient_metrics(t, r, x, u, *, times=TRANSIENT_TIMES, band: float = SETTLING_BAND,
                      horizon: float = EFFORT_HORIZON) -> dict:
    """The finite-time transient test of METHOD §6.1: |e| [nm] at ``times`` after the start, the
    settling time [ms] to |e| < ``band`` for good (None if the run never settles), and the control
    effort over the first ``horizon`` seconds: peak voltage [V] and total variation [V].

    ``t`` [s], ``r`` reference [m], ``x`` displacement [m], ``u`` voltage [V], one axis.
    """
    t = _vec("t", t)
    n = t.shape[0]
    r, x, u = (_vec(nm, v, n) for nm, v in (("r", r), ("x", x), ("u", u)))
    band = real("band", band, positive=True)
    e = np.abs(x - r)
    out = {}
    for tt in times:
        k = int(np.searchsorted(t, tt - 1e-12))
        out[f"e_{tt * 1e3:g}ms_nm"] = float(e[k]) * 1e9 if k < n else None
    outside = np.flatnonzero(e >= band)
    if outside.size == 0:
        out["settling_ms"] = float(t[0]) * 1e3
    elif outside[-1] + 1 < n:
        out["settling_ms"] = float(t[outside[-1] + 1]) * 1e3
    else:
        out["settling_ms"] = None
    h = t <= horizon + 1e-12
    out["u_peak_V"] = float(np.max(u[h]))
    out["effort_tv_V"] = float(np.sum(np.abs(np.diff(u[h]))))
    return out


def contact_metrics(t, r, x, *, t_start: float, x_contact: float) -> dict:
    """The contact phase of a run against an object whose surface is at ``x_contact`` [m]: over the
    evaluation window (t >= ``t_start``) the samples where the true displacement ``x`` [m] is beyond
    it; RMS and largest error there in per mille of the window's reference range (None when the
    stage never touches), the fraction of the window in contact and the number of engagements."""
    t = _vec("t", t)
    n = t.shape[0]
    r, x = _vec("r", r, n), _vec("x", x, n)
    x_contact = real("x_contact", x_contact)
    w = t >= real("t_start", t_start) - 1e-12
    rw, xw = r[w], x[w]
    span = float(rw.max() - rw.min()) if rw.size else 0.0
    inside = xw > x_contact
    out = {"contact_fraction": float(np.mean(inside)) if inside.size else 0.0,
           "contact_engagements": int(np.count_nonzero(np.diff(inside.astype(np.int8)) == 1) + int(inside[:1].sum()))}
    if inside.any() and span > 0:
        st = error_stats(xw[inside] - rw[inside], span)
        out["contact_rms_permille"], out["contact_max_permille"] = st["e_rms_permille"], st["e_max_permille"]
    else:
        out["contact_rms_permille"] = out["contact_max_permille"] = None
    return out
