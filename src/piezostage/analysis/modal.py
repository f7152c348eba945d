"""Resonances of a measured FRF: peak picking and a second-order (modal) fit around each peak.

:func:`find_resonances` finds the peaks of |H| (prominence above the smooth background) and fits,
on the band where |H| is within ``band_db`` of the peak, the local rational model

    H(s) ~ (b0 + b1 s + b2 s^2) / (s^2 + a1 s + a0),

by Levy's linearised least squares refined by Sanathanan-Koerner iterations (the equation error
weighted by the previous denominator, which converges to the output error). The numerator's three
terms absorb the background of the other modes, lags and delays over the narrow band. The pole
pair gives the natural frequency f_n = sqrt(a0) / (2 pi) and the damping ratio
zeta = a1 / (2 sqrt(a0)). Frequencies are scaled by the peak frequency for conditioning; the fit
is weighted by the coherence. A discrete-time (sampled) FRF near a resonance behaves locally like
the continuous one with the pole mapped back from z = e^{s T}, so the same fit applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validation import integer, real
from ..errors import DataError
from .frf import FRF

__all__ = ["Resonance", "find_resonances", "fit_mode"]


@dataclass(frozen=True)
class Resonance:
    """One fitted mode: ``f_hz`` natural frequency [Hz], ``zeta`` damping ratio [-], ``peak_hz``
    the frequency of the largest |H| [Hz], ``peak_db`` |H| there [dB], ``band_hz`` the fitted band,
    ``n_points`` lines used, ``fit_error`` relative RMS misfit of the local model [-]."""

    f_hz: float
    zeta: float
    peak_hz: float
    peak_db: float
    band_hz: tuple
    n_points: int
    fit_error: float

    def as_dict(self) -> dict:
        return {"f_hz": self.f_hz, "zeta": self.zeta, "peak_hz": self.peak_hz, "peak_db": self.peak_db,
                "band_hz": list(self.band_hz), "n_points": self.n_points, "fit_error": self.fit_error}


def fit_mode(f, H, *, weights=None, f_ref: float | None = None, iterations: int = 20) -> tuple[float, float, float]:
    """(f_n [Hz], zeta [-], relative RMS misfit) of the local second-order model fitted to the
    complex response ``H`` at ``f`` [Hz] (see the module docstring)

    ``weights``: per-line weights (default uniform); ``f_ref`` [Hz] the starting guess (default the
    peak); ``iterations`` of the Steiglitz-McBride refinement.
    """
    f = np.asarray(f, dtype=float)
    H = np.asarray(H, dtype=complex)
    if f.size < 6:
        raise DataError(f"a modal fit needs at least 6 lines in the band, got {f.size}")
    w0 = 2 * math.pi * (float(np.median(f)) if f_ref is None else f_ref)
    s = 2j * math.pi * f / w0
    wt = np.ones(f.size) if weights is None else np.asarray(weights, dtype=float)
    den = np.ones(f.size, dtype=complex)
    a0 = a1 = None
    for _ in range(iterations):
        # H (a0 + a1 s + s^2) - (b0 + b1 s + b2 s^2) = 0, weighted by 1/|den_prev|
        M = np.stack([H, H * s, -np.ones_like(s), -s, -s * s], axis=1)
        rhs = -H * s * s
        sc = wt / np.abs(den)
        Mr = np.concatenate([(M * sc[:, None]).real, (M * sc[:, None]).imag])
        rr = np.concatenate([(rhs * sc).real, (rhs * sc).imag])
        x, *_ = np.linalg.lstsq(Mr, rr, rcond=None)
        a0n, a1n = x[0], x[1]
        den = a0n + a1n * s + s * s
        if a0 is not None and abs(a0n - a0) <= 1e-12 * abs(a0n) and abs(a1n - a1) <= 1e-12 * max(abs(a1n), 1e-300):
            a0, a1 = a0n, a1n
            break
        a0, a1 = a0n, a1n
    b = x[2:]
    model = (b[0] + b[1] * s + b[2] * s * s) / den
    err = float(np.sqrt(np.mean(np.abs(model - H) ** 2) / np.mean(np.abs(H) ** 2)))
    if not a0 > 0:
        return math.nan, math.nan, err
    wn = math.sqrt(a0) * w0
    zeta = a1 / (2 * math.sqrt(a0))
    return wn / (2 * math.pi), float(zeta), err


def find_resonances(frf: FRF, *, f_min: float | None = None, f_max: float | None = None, max_modes: int = 5,
                    prominence_db: float = 6.0, band_db: float = 6.0, min_coherence: float = 0.8,
                    min_points: int = 7, max_fit_error: float = 0.2) -> list[Resonance]:
    """the resonances of ``frf`` in increasing frequency (see the module docstring).

    ``prominence_db``: a peak must stand this far above the surrounding |H| (scipy's prominence);
    ``band_db``: the fit uses the contiguous lines within this of the peak (at least
    ``min_points``, widened symmetrically when the peak is sharp for the line spacing); a peak whose
    band has a median coherence below ``min_coherence`` is noise; a peak whose local second-order model misses
    the data by more than ``max_fit_error`` (relative RMS) is not a resonance (noise, a notch edge).

    ``f_min``, ``f_max`` [Hz]: the band searched (default all); ``max_modes``: at most this many.
    """
    from scipy.signal import find_peaks

    if not isinstance(frf, FRF):
        raise DataError(f"frf must be an FRF (piezostage.analysis.estimate_frf), got {type(frf).__name__}")
    max_modes = integer("max_modes", max_modes, low=1, high=50)
    prominence_db = real("prominence_db", prominence_db, positive=True)
    band_db = real("band_db", band_db, positive=True)
    min_points = integer("min_points", min_points, low=6)
    min_coherence = real("min_coherence", min_coherence, low=0.0, high=1.0)
    ok = np.isfinite(frf.H) & (np.abs(frf.H) > 0)
    if f_min is not None:
        ok &= frf.f >= real("f_min", f_min, nonnegative=True)
    if f_max is not None:
        ok &= frf.f <= real("f_max", f_max, positive=True)
    f = frf.f[ok]
    H = frf.H[ok]
    coh = frf.coherence[ok]
    if f.size < min_points:
        return []
    mag = 20 * np.log10(np.abs(H))
    peaks, props = find_peaks(mag, prominence=prominence_db)
    if peaks.size == 0:
        return []
    out = []
    for i, prom in zip(peaks, props["prominences"]):
        lo = hi = i
        while lo > 0 and mag[lo - 1] >= mag[i] - band_db and mag[lo - 1] <= mag[lo] + 0.5:
            lo -= 1
        while hi < f.size - 1 and mag[hi + 1] >= mag[i] - band_db and mag[hi + 1] <= mag[hi] + 0.5:
            hi += 1
        while hi - lo + 1 < min_points and (lo > 0 or hi < f.size - 1):
            lo = max(0, lo - 1)
            hi = min(f.size - 1, hi + 1)
        sl = slice(lo, hi + 1)
        if np.median(coh[sl]) < min_coherence:
            continue
        try:
            fn, zeta, err = fit_mode(f[sl], H[sl], weights=coh[sl], f_ref=float(f[i]))
        except (DataError, np.linalg.LinAlgError):
            continue
        if not (math.isfinite(fn) and f[lo] * 0.8 <= fn <= f[hi] * 1.2 and 0 < zeta < 1 and err <= max_fit_error):
            continue
        out.append((prom, Resonance(f_hz=fn, zeta=zeta, peak_hz=float(f[i]), peak_db=float(mag[i]),
                                    band_hz=(float(f[lo]), float(f[hi])), n_points=hi - lo + 1, fit_error=err)))
    out = [r for _, r in sorted(out, key=lambda pr: -pr[0])[:max_modes]]
    out.sort(key=lambda r: r.f_hz)
    return out
