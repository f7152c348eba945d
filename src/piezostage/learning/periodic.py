"""Operations on one period of a periodic signal, exact in the frequency domain (the DFT of the
period): zero-phase filtering, spectral derivatives, frequency responses applied at the harmonics.

A period of N samples at ``fs`` [Hz] has the harmonics ``harmonics(N, fs)`` = k fs / N, k = 0..N/2.
"""

from __future__ import annotations

import numpy as np

from .._validation import real
from ..errors import ParameterError

__all__ = ["harmonics", "zero_phase_lowpass", "spectral_derivatives", "apply_response", "from_spectrum", "first_order_lag",
           "reference_period"]


def harmonics(n: int, fs: float) -> np.ndarray:
    """the frequencies [Hz] of the rfft bins of a period of ``n`` samples at ``fs``"""
    return np.fft.rfftfreq(int(n), 1.0 / float(fs))


def zero_phase_lowpass(f, cutoff: float, order: int = 4) -> np.ndarray:
    """the real (zero-phase) gain 1 / (1 + (f/cutoff)^(2 order)) at ``f`` [Hz]: a Butterworth low-pass
    of ``order`` run forward and backward (|H|^2), flat to 1 in the pass band (no steady offset
    from a Q-filter that is not exactly 1 where the learning works)"""
    cutoff = real("q_cutoff", cutoff, positive=True)
    return 1.0 / (1.0 + (np.asarray(f, dtype=float) / cutoff) ** (2 * int(order)))


def spectral_derivatives(x: np.ndarray, fs: float) -> np.ndarray:
    """(N, 3) value, first and second derivative [/s, /s^2] of the trigonometric interpolant of one
    period ``x`` (the Nyquist bin, whose derivative is ambiguous, is dropped from the derivatives)"""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    X = np.fft.rfft(x)
    w = 2j * np.pi * harmonics(n, fs)
    if n % 2 == 0:
        w[-1] = 0.0
    return np.column_stack([x, np.fft.irfft(w * X, n), np.fft.irfft(w * w * X, n)])


def from_spectrum(X, n: int) -> np.ndarray:
    """the real period of ``n`` samples whose rfft is ``X`` (imaginary parts of the DC and Nyquist bins,
    which a real signal cannot have, dropped)"""
    X = np.asarray(X, dtype=complex).copy()
    X[0] = X[0].real
    if n % 2 == 0:
        X[-1] = X[-1].real
    return np.fft.irfft(X, n)


def apply_response(x: np.ndarray, H: np.ndarray) -> np.ndarray:
    """one period ``x`` through the frequency response ``H`` given at its harmonics (periodic steady state)"""
    x = np.asarray(x, dtype=float)
    return from_spectrum(np.asarray(H, dtype=complex) * np.fft.rfft(x), x.shape[0])


def first_order_lag(f, bandwidth: float) -> np.ndarray:
    """1 / (1 + j f / bandwidth) at ``f`` [Hz] (a sensor's first-order low-pass, continuous); 1 when
    ``bandwidth`` is 0 (not given)"""
    bw = real("sensor_bandwidth", bandwidth, nonnegative=True)
    f = np.asarray(f, dtype=float)
    return np.ones(f.shape, dtype=complex) if bw == 0 else 1.0 / (1.0 + 1j * f / bw)


def reference_period(reference, fs: float, period: float | None = None) -> np.ndarray:
    """one period of ``reference`` (a Signal with a ``period``, a sum of sines, or give ``period`` [s])
    sampled at ``fs``: a whole number of samples per period is required"""
    fs = real("fs", fs, positive=True)
    if period is None:
        period = getattr(reference, "period", None)
    if period is None:
        f = np.asarray(getattr(reference, "frequencies", []), dtype=float)
        f = f[f > 0]
        if f.size:
            micro = np.round(f * 1e6).astype(np.int64)
            if np.all(np.abs(micro - f * 1e6) < 1e-3):
                period = 1e6 / float(np.gcd.reduce(micro))
    if period is None:
        raise ParameterError("the reference has no period: give period= [s] (learning needs a periodic reference)")
    period = real("period", period, positive=True)
    n = period * fs
    if abs(n - round(n)) > 1e-6 * n or round(n) < 8:
        raise ParameterError(f"a period of {period:g} s at {fs:g} Hz is {n:.6g} samples: learning needs a whole number (>= 8)")
    return np.asarray(reference(np.arange(int(round(n))) / fs), dtype=float)
