"""Stability margins and bandwidth of a loop gain given as a frequency response (issue 13, item 3).

:func:`loop_margins` works on L(f) sampled on any increasing grid, a dense model grid or the lines
of a measurement alike, so that margins from a linearisation and from a measurement on the twin
are computed by one procedure. With ``exact=L(f)`` (a callable) every crossing found on the grid
is refined by root finding on the exact response.

* gain crossovers |L| = 1 (log-log interpolation), phase margin PM = 180 deg + arg L there,
  wrapped to (-180, 180];
* phase crossovers, where L crosses the negative real axis (the unwrapped phase passes
  -180 + 360 n), gain margin GM = -20 log10 |L| there;
* the reported GM and PM are those nearest to instability (smallest |GM| in dB, smallest |PM|),
  every crossing is listed;
* modulus margin min |1 + L| = 1/M_s (the distance of the Nyquist curve to -1) and its frequency;
* closed-loop bandwidth: the first frequency where |T| = |L / (1 + L)| falls below -3 dB, and
  the sensitivity bandwidth, where |S| = |1 / (1 + L)| first reaches -3 dB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError

__all__ = ["Margins", "loop_margins"]

_SQ = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class Margins:
    """Margins of a loop gain; frequencies in Hz, ``nan`` where a crossing does not exist.

    ``phase_crossover_hz`` where the phase crosses -180 deg (the gain margin's frequency),
    ``gain_crossover_hz`` where |L| = 1 (the phase margin's), ``peak_sensitivity_hz`` where |S| peaks.
    """

    gain_margin_db: float
    """gain margin [dB] at the phase crossover nearest to instability (inf: no phase crossover)"""
    phase_crossover_hz: float
    phase_margin_deg: float
    """phase margin [deg] at the gain crossover nearest to instability (inf: no gain crossover)"""
    gain_crossover_hz: float
    modulus_margin: float
    """min |1 + L| [-]"""
    peak_sensitivity: float
    """M_s = 1 / modulus margin [-]"""
    peak_sensitivity_hz: float
    bandwidth_hz: float
    """first frequency where |T| < 1/sqrt(2)"""
    sensitivity_bandwidth_hz: float
    """first frequency where |S| >= 1/sqrt(2)"""
    gain_crossovers: tuple = ()
    """all (f [Hz], PM [deg])"""
    phase_crossovers: tuple = ()
    """all (f [Hz], GM [dB])"""
    f_range: tuple = field(default=(math.nan, math.nan))
    """frequency range the margins were searched on [Hz]"""

    def as_dict(self) -> dict:
        return {"gain_margin_db": self.gain_margin_db, "phase_crossover_hz": self.phase_crossover_hz,
                "phase_margin_deg": self.phase_margin_deg, "gain_crossover_hz": self.gain_crossover_hz,
                "modulus_margin": self.modulus_margin, "peak_sensitivity": self.peak_sensitivity,
                "peak_sensitivity_hz": self.peak_sensitivity_hz, "bandwidth_hz": self.bandwidth_hz,
                "sensitivity_bandwidth_hz": self.sensitivity_bandwidth_hz,
                "gain_crossovers": [list(c) for c in self.gain_crossovers],
                "phase_crossovers": [list(c) for c in self.phase_crossovers], "f_range_hz": list(self.f_range)}


def _interp_log(f0, f1, t):
    return math.exp(math.log(f0) + t * (math.log(f1) - math.log(f0)))


def _root(fun, a, b):
    from scipy.optimize import brentq

    fa, fb = fun(a), fun(b)
    if not (np.isfinite(fa) and np.isfinite(fb)) or fa * fb > 0:
        return None
    if fa == 0:
        return a
    if fb == 0:
        return b
    return brentq(fun, a, b, xtol=1e-12 * b, rtol=1e-12)


def _pm(phase_deg: float) -> float:
    """180 + the phase wrapped to (-360, 0]: the phase margin in (-180, 180]"""
    w = phase_deg - 360.0 * math.ceil(phase_deg / 360.0)
    return 180.0 + w


def loop_margins(f, L, *, exact=None) -> Margins:
    """margins of the loop gain ``L`` (complex) at the frequencies ``f`` [Hz] (see the module
    docstring); ``exact`` an optional callable f [Hz] -> L(f) for the refinement of the crossings"""
    f = np.asarray(f, dtype=float).ravel()
    L = np.asarray(L, dtype=complex).ravel()
    if f.shape != L.shape:
        raise DataError(f"f and L must have one length, got {f.size} and {L.size}")
    ok = np.isfinite(f) & np.isfinite(L) & (f > 0) & (np.abs(L) > 0)
    f, L = f[ok], L[ok]
    if f.size < 2:
        raise DataError("the loop gain needs at least two finite points")
    order = np.argsort(f)
    f, L = f[order], L[order]

    def ex(x):
        return complex(np.asarray(exact(np.array([x]))).ravel()[0])

    mag = np.abs(L)
    lm = np.log(mag)
    ph = np.degrees(np.unwrap(np.angle(L)))

    # gain crossovers
    gcs = []
    for i in np.flatnonzero(np.sign(lm[:-1]) * np.sign(lm[1:]) <= 0):
        if lm[i] == lm[i + 1]:
            continue
        t = -lm[i] / (lm[i + 1] - lm[i])
        fc = _interp_log(f[i], f[i + 1], t)
        phc = ph[i] + t * (ph[i + 1] - ph[i])
        if exact is not None:
            r = _root(lambda x: math.log(abs(ex(x))), f[i], f[i + 1])
            if r is not None:
                fc = r
                phc = math.degrees(np.angle(ex(fc)))
        gcs.append((float(fc), float(_pm(phc))))
    gcs = sorted(set(gcs))

    # phase crossovers: the unwrapped phase passes -180 + 360 n
    pcs = []
    branch = np.floor((ph + 180.0) / 360.0)
    for i in np.flatnonzero(np.diff(branch) != 0):
        for nb in range(int(min(branch[i], branch[i + 1])) + 1, int(max(branch[i], branch[i + 1])) + 1):
            target = nb * 360.0 - 180.0
            t = (target - ph[i]) / (ph[i + 1] - ph[i])
            fc = _interp_log(f[i], f[i + 1], t)
            mc = math.exp(lm[i] + t * (lm[i + 1] - lm[i]))
            if exact is not None:
                r = _root(lambda x: ex(x).imag, f[i], f[i + 1])
                if r is not None and ex(r).real < 0:
                    fc = r
                    mc = abs(ex(fc))
            pcs.append((float(fc), float(-20.0 * math.log10(mc))))
    pcs = sorted(set(pcs))

    gm, fgm = (math.inf, math.nan)
    if pcs:
        fgm, gm = min(pcs, key=lambda c: abs(c[1]))
    pm, fpm = (math.inf, math.nan)
    if gcs:
        fpm, pm = min(gcs, key=lambda c: abs(c[1]))

    # modulus margin
    d = np.abs(1.0 + L)
    i = int(np.argmin(d))
    mm, fmm = float(d[i]), float(f[i])
    if exact is not None and 0 < i < f.size - 1:
        from scipy.optimize import minimize_scalar

        res = minimize_scalar(lambda x: abs(1.0 + ex(x)), bounds=(f[i - 1], f[i + 1]), method="bounded",
                              options={"xatol": 1e-9 * f[i]})
        if res.success and res.fun < mm:
            mm, fmm = float(res.fun), float(res.x)

    # bandwidths
    def first_cross(vals, below: bool, fun):
        arr = vals - _SQ
        idx = np.flatnonzero((arr[:-1] >= 0) & (arr[1:] < 0)) if below else np.flatnonzero((arr[:-1] < 0) & (arr[1:] >= 0))
        if (below and arr[0] < 0) or (not below and arr[0] >= 0):
            return math.nan  # already past the threshold at the lowest frequency
        if idx.size == 0:
            return math.nan
        j = int(idx[0])
        t = arr[j] / (arr[j] - arr[j + 1])
        fc = _interp_log(f[j], f[j + 1], t)
        if exact is not None:
            r = _root(lambda x: fun(ex(x)) - _SQ, f[j], f[j + 1])
            if r is not None:
                fc = r
        return float(fc)

    T = np.abs(L / (1.0 + L))
    S = 1.0 / d
    bw = first_cross(T, True, lambda l_: abs(l_ / (1.0 + l_)))
    sbw = first_cross(S, False, lambda l_: 1.0 / abs(1.0 + l_))
    return Margins(gain_margin_db=float(gm), phase_crossover_hz=float(fgm), phase_margin_deg=float(pm),
                   gain_crossover_hz=float(fpm), modulus_margin=mm, peak_sensitivity=1.0 / mm if mm > 0 else math.inf,
                   peak_sensitivity_hz=fmm, bandwidth_hz=bw, sensitivity_bandwidth_hz=sbw,
                   gain_crossovers=tuple(gcs), phase_crossovers=tuple(pcs), f_range=(float(f[0]), float(f[-1])))
