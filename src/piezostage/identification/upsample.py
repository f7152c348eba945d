"""Interpolation of sampled inputs onto a finer integration grid.

* periodic records: band-limited (zero-padded FFT) interpolation of whole periods, exact for a
  periodic band-limited input;
* other records: windowed-sinc (Kaiser, beta 8) polyphase FIR interpolation (``scipy.signal.
  resample_poly``) after padding with reflected samples, accurate over the input's band up to
  about 0.8 of the Nyquist frequency; a zero-order hold (``"zoh"``) repeats each sample, which is
  what a DAC does.

All functions return the values on the grid t = j*dt/factor, j = 0 .. factor*(n-1) (the last
input sample included), i.e. ``factor*(n-1) + 1`` points.
"""

from __future__ import annotations

import numpy as np

from .._validation import finite_array, integer
from ..errors import ParameterError

__all__ = ["upsample", "METHODS"]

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


def _sinc(u: np.ndarray, factor: int) -> np.ndarray:
    from scipy.signal import resample_poly

    n = u.shape[0]
    pad = min(n - 1, 64)
    ext = np.concatenate((2 * u[0] - u[pad:0:-1], u, 2 * u[-1] - u[-2:-pad - 2:-1])) if pad > 0 else u
    fine = resample_poly(ext, factor, 1, window=("kaiser", 8.0), padtype="line")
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
