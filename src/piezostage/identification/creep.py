"""Creep: a bank of first-order lags with fixed, log-spaced time constants and fitted gains.

Piezo actuators keep moving after the input settles (creep): after a step the displacement grows
about logarithmically in time over decades. A sum of first-order lags whose time constants are
spread geometrically over those decades reproduces such a response (a Prony series), and with
the time constants fixed the gains enter linearly: the fit projects them out of every residual
together with the output offset (variable projection), so creep adds no search dimension.

Two structures (``drive``):

* ``"displacement"`` (hysteresis on the input side, creep on its output, a Hammerstein chain):
  y = x_H + sum_i c_i L_i[x_H], x_H the family's own simulated displacement [m]; gains c_i [-];
* ``"input"`` (a creep branch in parallel with the hysteresis, driven by the input):
  y = x_H + sum_i c_i L_i[u]; gains c_i [m per input unit].

L_i is the unit-gain lag tau_i x' = v - x from x = 0 at the record's first sample (the model is
at rest at zero input before it), integrated exactly for an input linear between samples. The
time constants follow from the fitted record (``creep_taus``) and are stored in the model.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError

__all__ = ["DRIVES", "creep_taus", "log_taus", "creep_start", "lag_bank", "creep_output", "GAIN_UNITS"]

#: what drives the lags (see the module doc)
DRIVES = ("displacement", "input")
#: unit of the gains, by drive (input unit substituted for "input")
GAIN_UNITS = {"displacement": "-", "input": "m/{unit}"}


def creep_taus(n: int, dt: float, duration: float) -> tuple[float, ...]:
    """``n`` time constants [s] spread geometrically from max(20 dt, duration/100) to 3 x duration
    (a record of ``duration`` [s] sampled every ``dt`` [s])"""
    if n < 1:
        return ()
    lo = max(20.0 * dt, duration / 100.0)
    hi = max(3.0 * duration, 2.0 * lo)
    if n == 1:
        return (float(math.sqrt(lo * hi)),)
    return tuple(float(t) for t in np.geomspace(lo, hi, n))


def log_taus(dt: float, duration: float, ratio: float = 3.0) -> tuple[float, ...]:
    """time constants [s] a factor ``ratio`` apart from max(20 dt, duration/100) to 30 x duration:
    with one common gain their step response grows as log(t) over those decades"""
    lo = max(20.0 * dt, duration / 100.0)
    hi = 30.0 * duration
    n = int(math.ceil(math.log(hi / lo) / math.log(ratio))) + 1
    return tuple(float(t) for t in np.geomspace(lo, hi, n))


def creep_start(skip: int, n_warm: int, period: int) -> tuple[str, int, int]:
    """(initial, n_warm, skip) of a model with creep on a record whose input repeats and does not start
    at rest (which a model without creep fits in periodic steady state): a creeping output is not
    periodic, so the record is compared sample by sample. A start-up transient of the output
    (``skip`` > 0) says the stage was at rest before the record: it is simulated from rest, and its
    first input period is not compared (the hysteresis state before it is unknown). Without one, the
    input ran before the record: ``n_warm`` periods are simulated first (the estimator searches how
    many)."""
    if skip > 0:
        return "rest", 0, max(skip, period)
    return "warm", n_warm, skip


def lag_bank(v, dt: float, taus) -> np.ndarray:
    """(len(v), len(taus)): each unit-gain lag tau x' = v - x driven by ``v`` (linear between the
    samples), x = 0 at the first sample"""
    from scipy.signal import lfilter

    v = np.ascontiguousarray(v, dtype=float)
    out = np.zeros((v.size, len(taus)))
    if v.size < 2:
        return out
    for i, tau in enumerate(taus):
        if not tau > 0:
            raise ParameterError(f"creep time constants must be > 0 s, got {tau!r}")
        r = dt / tau
        one_a = -math.expm1(-r)  # 1 - a, accurate for long lags
        a = 1.0 - one_a
        q = one_a / r  # (tau/dt)(1 - a)
        b0, b1 = 1.0 - q, q - a
        # x_{k+1} = a x_k + b0 v_{k+1} + b1 v_k, x_0 = 0
        out[1:, i] = lfilter([b0, b1], [1.0, -a], v[1:], zi=[b1 * v[0]])[0]
    return out


def creep_output(drive: str, taus, gains, x_h, u, dt: float) -> np.ndarray:
    """the creep term sum_i c_i L_i[v] [m], v = ``x_h`` (displacement drive) or ``u`` (input drive)"""
    if not len(taus):
        return np.zeros_like(np.asarray(x_h, dtype=float))
    v = x_h if drive == "displacement" else u
    return lag_bank(v, dt, taus) @ np.asarray(gains, dtype=float)
