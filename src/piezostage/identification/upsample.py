"""Interpolation of sampled inputs onto a finer integration grid.

* periodic records: band-limited (zero-padded FFT) interpolation of whole periods, exact for a
  periodic band-limited input;
* other records: windowed-sinc polyphase FIR interpolation (``scipy.signal.resample_poly``; a
  Kaiser-window FIR of +-64 input samples, cut-off at 0.9 of the Nyquist rate, 140 dB stop band)
  after padding with reflected samples: it matches a band-limited generator (the input's samples
  of a signal without content above ~0.8 of the Nyquist rate) to about 1e-8 of the signal's RMS
  more than 64 samples from the record's ends (Kaiser beta 8 with +-10 samples, used before: 4e-5;
  linear interpolation: 5e-3 at 0.1 of the Nyquist rate); a zero-order hold (``"zoh"``) repeats each sample, which is
  what a DAC does.

All functions return the values on the grid t = j*dt/factor, j = 0 .. factor*(n-1) (the last
input sample included), i.e. ``factor*(n-1) + 1`` points.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import finite_array, integer
from ..errors import ParameterError

__all__ = ["upsample", "fft_period", "shift_fine", "fine_input", "METHODS"]

METHODS = ("fft", "sinc", "zoh", "linear")


def _fft(u: np.ndarray, factor: int) -> np.ndarray:
    n = u.shape[0]
    m = n * factor
    spec = np.fft.rfft(u)
    padded = np.zeros(m // 2 + 1, dtype=complex)
    padded[: spec.shape[0]] = spec
    if n % 2 == 0:
        padded[n // 2] *= 0.5  # split the Nyquist line between +/- fs/2
    fine = np.fft.irfft(padded, n=m) * (m / n)
    return np.concatenate((fine, fine[:1]))[: factor * (n - 1) + 1] if n > 1 else fine[:1]


#: the windowed-sinc interpolator: half-length [input samples], cut-off [fraction of the input's
#: Nyquist rate] and stop-band attenuation [dB] of its Kaiser-window FIR
SINC_HALF, SINC_CUT, SINC_ATTEN = 64, 0.9, 140.0


def _sinc_filter(factor: int) -> np.ndarray:
    from scipy.signal import firwin, kaiser_beta

    return firwin(2 * SINC_HALF * factor + 1, SINC_CUT / factor, window=("kaiser", kaiser_beta(SINC_ATTEN)))


def _sinc(u: np.ndarray, factor: int) -> np.ndarray:
    from scipy.signal import resample_poly

    n = u.shape[0]
    pad = min(n - 1, SINC_HALF + 16)
    ext = np.concatenate((2 * u[0] - u[pad:0:-1], u, 2 * u[-1] - u[-2:-pad - 2:-1])) if pad > 0 else u
    fine = resample_poly(ext, factor, 1, window=_sinc_filter(factor), padtype="line")
    start = pad * factor
    out = fine[start:start + factor * (n - 1) + 1].copy()
    out[::factor] = u  # keep the samples themselves exact
    return out


def upsample(u, factor: int, *, method: str = "sinc") -> np.ndarray:
    """``u`` (n,) interpolated onto ``factor`` points per sample period (``factor*(n-1)+1`` points).

    ``method``: ``"fft"`` (``u`` holds whole periods of a periodic signal), ``"sinc"`` (windowed
    sinc), ``"zoh"`` (hold each sample until the next) or ``"linear"``.

    >>> upsample([0.0, 1.0, 0.0, -1.0], 2, method="fft").round(3).tolist()
    [0.0, 0.707, 1.0, 0.707, 0.0, -0.707, -1.0]
    """
    x = np.ascontiguousarray(finite_array("u", u, ndim=1))
    factor = integer("factor", factor, low=1)
    if method not in METHODS:
        raise ParameterError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    if x.size < 2 or factor == 1:
        return x.copy()
    if method == "fft":
        return _fft(x, factor)
    if method == "zoh":
        out = np.repeat(x, factor)[: factor * (x.size - 1) + 1]
        return out
    if method == "linear":
        return np.interp(np.arange(factor * (x.size - 1) + 1) / factor, np.arange(x.size), x)
    if x.size < 4:
        return np.interp(np.arange(factor * (x.size - 1) + 1) / factor, np.arange(x.size), x)
    return _sinc(x, factor)


def fft_period(u_period: np.ndarray, factor: int, delay: float = 0.0) -> np.ndarray:
    """one period upsampled band-limited: ``factor*P`` points starting at the first sample, the
    periodic signal delayed by ``delay`` samples (a phase shift: exact for any fraction)"""
    P = u_period.size
    m = P * factor
    spec = np.fft.rfft(u_period)
    if delay != 0.0:
        spec = spec * np.exp(-2j * np.pi * np.arange(spec.size) * (delay / P))
    padded = np.zeros(m // 2 + 1, dtype=complex)
    padded[: spec.size] = spec
    if P % 2 == 0:
        padded[P // 2] *= 0.5
    return np.fft.irfft(padded, n=m) * (m / P)


def shift_fine(uh: np.ndarray, shift: float) -> np.ndarray:
    """``uh`` (a fine-grid signal) delayed by ``shift`` >= 0 fine-grid points, linear interpolation
    between the points, the first value held before the start"""
    if shift <= 0.0:
        return uh
    ns = math.floor(shift)
    b = shift - ns
    ext = np.concatenate((np.full(ns + 1, uh[0]), uh))
    n = uh.size
    # ext[i + ns + 1] = uh[i]: the delayed value at j is (1 - b) uh[j - ns] + b uh[j - ns - 1]
    return (1.0 - b) * ext[1:n + 1] + b * ext[:n]


def fine_input(u, factor, *, periodic=False, frac=0.0) -> np.ndarray:
    """``u`` interpolated onto ``factor`` points per sample (band-limited FFT when ``periodic``,
    windowed sinc otherwise), delayed by ``frac`` of a sample (periodic: exact phase shift; else
    linear interpolation on the fine grid, u[0] held before)"""
    if periodic and frac > 0.0:
        one = fft_period(np.asarray(u, dtype=float), factor, delay=frac)
        return np.concatenate((one, one[:1]))[: factor * (u.size - 1) + 1]
    uh = upsample(u, factor, method="fft" if periodic else "sinc")
    return shift_fine(uh, frac * factor)
