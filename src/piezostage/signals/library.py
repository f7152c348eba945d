"""The signals of the paper and of the field: the paper's two excitations, biased sinusoids, the
multi-frequency reference, multisine, chirp, step and triangle, each with analytic derivatives.

Excitations (``paper_sine``, ``paper_multi``) are DAC voltages in V; references are displacements in m.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import real
from ..errors import ParameterError
from .base import Signal

__all__ = [
    "Constant",
    "Sines",
    "Chirp",
    "Step",
    "Triangle",
    "paper_sine",
    "paper_multi",
    "sine_reference",
    "multi_reference",
    "transient_reference",
]


class Constant(Signal):
    """s(t) = value

    ``unit``: the unit of the value ("m" or "V").
    """

    def __init__(self, value: float, unit: str = ""):
        self.value = real("value", value)
        self.unit = unit

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        return np.full_like(t, self.value), np.zeros_like(t), np.zeros_like(t)

    def __repr__(self):
        return f"Constant({self.value!r})"


class Sines(Signal):
    """s(t) = offset + sum_i a_i sin(2 pi f_i t + phi_i)

    ``offset``; ``amplitudes`` a_i, ``frequencies`` f_i [Hz], ``phases`` phi_i [rad]; ``unit`` of the values.
    """

    def __init__(self, offset: float, amplitudes, frequencies, phases, unit: str = ""):
        self.offset = real("offset", offset)
        self.amplitudes = np.atleast_1d(np.asarray(amplitudes, dtype=float))
        self.frequencies = np.atleast_1d(np.asarray(frequencies, dtype=float))
        self.phases = np.atleast_1d(np.asarray(phases, dtype=float))
        if not (self.amplitudes.shape == self.frequencies.shape == self.phases.shape) or self.amplitudes.ndim != 1:
            raise ParameterError("amplitudes, frequencies and phases must be 1-D and of one length, got shapes "
                                 f"{self.amplitudes.shape}, {self.frequencies.shape}, {self.phases.shape}")
        for name, arr in (("amplitudes", self.amplitudes), ("frequencies", self.frequencies), ("phases", self.phases)):
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"{name} must be finite, got {arr!r}")
        if np.any(self.frequencies < 0):
            raise ParameterError(f"frequencies must be >= 0 Hz, got {self.frequencies!r}")
        self.unit = unit

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        w = 2 * np.pi * self.frequencies
        s = np.full_like(t, self.offset)
        sd = np.zeros_like(t)
        sdd = np.zeros_like(t)
        for a, wi, ph in zip(self.amplitudes, w, self.phases):
            arg = wi * t + ph
            sn, cs = np.sin(arg), np.cos(arg)
            s += a * sn
            sd += a * wi * cs
            sdd -= a * wi * wi * sn
        return s, sd, sdd

    def bounds(self) -> tuple[float, float]:
        """(min, max) over one common period, sampled densely"""
        f = self.frequencies[self.frequencies > 0]
        if f.size == 0:
            return self.offset, self.offset
        period = 1.0 / np.gcd.reduce(np.round(f * 1e6).astype(np.int64)) * 1e6 if f.size > 1 else 1.0 / f[0]
        period = min(period, 100.0 / f.min())
        t = np.linspace(0.0, period, 20001)
        v = self(t)
        return float(v.min()), float(v.max())

    def __repr__(self):
        return f"Sines(offset={self.offset!r}, amplitudes={self.amplitudes.tolist()!r}, frequencies={self.frequencies.tolist()!r}, phases={self.phases.tolist()!r})"


def paper_sine() -> Sines:
    """the paper's sinusoidal excitation u_X = 1 - sin(10 pi t + pi/2) V (5 Hz, 0 to 2 V)"""
    s = Sines(1.0, [-1.0], [5.0], [math.pi / 2], unit="V")
    s.name = "paper-sine"
    return s


def paper_multi() -> Sines:
    """the paper's multi-frequency excitation u_X = 3 - 1.8 sin(40 pi t + pi/2) - 1.2 sin(32 pi t + pi/2) V"""
    s = Sines(3.0, [-1.8, -1.2], [20.0, 16.0], [math.pi / 2, math.pi / 2], unit="V")
    s.name = "paper-multi"
    return s


def seed_sine() -> Sines:
    """deprecated name of :func:`paper_sine` (warns)"""
    _deprecated("seed_sine", "paper_sine")
    return paper_sine()


def seed_multi() -> Sines:
    """deprecated name of :func:`paper_multi` (warns)"""
    _deprecated("seed_multi", "paper_multi")
    return paper_multi()


def _deprecated(old: str, new: str) -> None:
    import warnings

    warnings.warn(f"{old}() is deprecated: use {new}() (the same excitation)", DeprecationWarning, stacklevel=3)


def sine_reference(frequency: float, *, span: float = 20e-6, bias: float = 10e-6, phase: float = 0.0) -> Sines:
    """biased sinusoid x_d = bias + (span/2)(1 - cos(2 pi f t + phase)) [m] (METHOD §6.1)

    ``frequency`` f [Hz], ``span`` [m], ``bias`` [m], ``phase`` [rad].
    """
    f = real("frequency", frequency, positive=True)
    span = real("span", span, positive=True)
    bias = real("bias", bias)
    s = Sines(bias + span / 2, [-span / 2], [f], [math.pi / 2 + phase], unit="m")
    s.name = f"sine-{f:g}hz"
    return s


def multi_reference(*, amplitude: float = 5e-6, bias: float = 10e-6) -> Sines:
    """multi-frequency reference x_d = bias + A [3 - 1.8 cos(2 pi 20 t) - 1.2 cos(2 pi 16 t)] [m] (METHOD §6.1)

    ``amplitude`` A [m] and ``bias`` [m].
    """
    a = real("amplitude", amplitude, positive=True)
    b = real("bias", bias)
    s = Sines(b + 3 * a, [-1.8 * a, -1.2 * a], [20.0, 16.0], [math.pi / 2, math.pi / 2], unit="m")
    s.name = "multi"
    return s


def transient_reference(*, mean: float = 20e-6, amplitude: float = 10e-6, frequency: float = 10.0) -> Sines:
    """finite-time transient test reference x_d = 20 um + 10 um sin(2 pi 10 t) (METHOD §6.1)

    ``mean`` [m] + ``amplitude`` [m] x sin(2 pi ``frequency`` [Hz] t), by default the values above.
    """
    s = Sines(real("mean", mean), [real("amplitude", amplitude)], [real("frequency", frequency, positive=True)], [0.0], unit="m")
    s.name = "transient"
    return s


class Chirp(Signal):
    """s(t) = offset + a w(t) sin(phi(t)), linear (f0 + (f1-f0) t/T) or exponential frequency sweep over T;
    ``taper`` > 0 fades the sweep in and out with raised-cosine windows w(t) over that fraction of T
    each (exact derivatives; w = 0 outside [0, T]); taper = 0 is the plain sweep (w = 1)

    ``amplitude`` a, ``duration`` T [s], ``method`` "linear" or "exponential", ``unit`` of the values.
    """

    def __init__(self, *, amplitude: float, f0: float, f1: float, duration: float, offset: float = 0.0,
                 method: str = "linear", taper: float = 0.0, unit: str = ""):
        self.a = real("amplitude", amplitude)
        self.f0 = real("f0", f0, positive=True)
        self.f1 = real("f1", f1, positive=True)
        self.T = real("duration", duration, positive=True)
        self.offset = real("offset", offset)
        if method not in ("linear", "exponential"):
            raise ParameterError(f"method must be 'linear' or 'exponential', got {method!r}")
        self.method = method
        self.taper = real("taper", taper, low=0.0, high=0.5)
        self.unit = unit

    def _phase(self, t):
        f0, f1, T = self.f0, self.f1, self.T
        if self.method == "linear":
            kk = (f1 - f0) / T
            return 2 * np.pi * (f0 * t + 0.5 * kk * t * t), 2 * np.pi * (f0 + kk * t), 2 * np.pi * kk * np.ones_like(t)
        if f1 == f0:
            return 2 * np.pi * f0 * t, 2 * np.pi * f0 * np.ones_like(t), np.zeros_like(t)
        beta = math.log(f1 / f0) / T
        f = f0 * np.exp(beta * t)
        return 2 * np.pi * (f - f0) / beta, 2 * np.pi * f, 2 * np.pi * beta * f

    def _window(self, t):
        """raised-cosine fade-in/out w(t) and its first two derivatives"""
        if self.taper == 0.0:
            one = np.ones_like(t)
            return one, np.zeros_like(t), np.zeros_like(t)
        L = self.taper * self.T
        # distance into the nearest edge, and the sign of its time derivative
        d_in = t
        d_out = self.T - t
        use_in = d_in <= d_out
        d = np.where(use_in, d_in, d_out)
        sg = np.where(use_in, 1.0, -1.0)
        x = np.clip(d / L, 0.0, 1.0)
        ramp = (d > 0) & (d < L)
        w = np.where(d <= 0, 0.0, 0.5 - 0.5 * np.cos(np.pi * x))
        wd = np.where(ramp, sg * 0.5 * np.pi / L * np.sin(np.pi * x), 0.0)
        wdd = np.where(ramp, 0.5 * (np.pi / L) ** 2 * np.cos(np.pi * x), 0.0)
        return w, wd, wdd

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        ph, w, wd = self._phase(t)
        sn, cs = np.sin(ph), np.cos(ph)
        if self.taper == 0.0:
            return self.offset + self.a * sn, self.a * w * cs, self.a * (wd * cs - w * w * sn)
        g, gd, gdd = self._window(t)
        s = sn
        sd = w * cs
        sdd = wd * cs - w * w * sn
        return (self.offset + self.a * g * s, self.a * (gd * s + g * sd),
                self.a * (gdd * s + 2.0 * gd * sd + g * sdd))

    def __repr__(self):
        return (f"Chirp(amplitude={self.a}, f0={self.f0}, f1={self.f1}, duration={self.T}, method={self.method!r}"
                + (f", taper={self.taper}" if self.taper else "") + ")")


class Step(Signal):
    """step from ``initial`` to ``final`` at ``t0``; with ``rise > 0`` a C2 quintic ramp over ``rise`` seconds
    (finite derivatives), with ``rise = 0`` an ideal step (derivatives zero almost everywhere)

    ``unit``: the unit of the values ("m" or "V").
    """

    def __init__(self, *, final: float, initial: float = 0.0, t0: float = 0.0, rise: float = 0.0, unit: str = ""):
        self.initial = real("initial", initial)
        self.final = real("final", final)
        self.t0 = real("t0", t0, nonnegative=True)
        self.rise = real("rise", rise, nonnegative=True)
        self.unit = unit

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        d = self.final - self.initial
        if self.rise == 0:
            return np.where(t >= self.t0, self.final, self.initial), np.zeros_like(t), np.zeros_like(t)
        T = self.rise
        x = np.clip((t - self.t0) / T, 0.0, 1.0)
        inside = (t > self.t0) & (t < self.t0 + T)
        s = self.initial + d * x ** 3 * (10 - 15 * x + 6 * x * x)
        sd = np.where(inside, d * 30 * x * x * (1 - x) ** 2 / T, 0.0)
        sdd = np.where(inside, d * 60 * x * (1 - x) * (1 - 2 * x) / T**2, 0.0)
        return s, sd, sdd

    def __repr__(self):
        return f"Step(final={self.final}, initial={self.initial}, t0={self.t0}, rise={self.rise})"


class Triangle(Signal):
    """symmetric triangle wave between ``low`` and ``high`` with frequency ``frequency``, starting at
    ``low`` and rising; first derivative piecewise constant, second derivative zero (except at the
    corners, where it is undefined and reported as 0)

    ``unit``: the unit of the values ("m" or "V").
    """

    def __init__(self, *, low: float, high: float, frequency: float, unit: str = ""):
        self.low = real("low", low)
        self.high = real("high", high)
        self.f = real("frequency", frequency, positive=True)
        if self.high <= self.low:
            raise ParameterError(f"high must be > low, got low={self.low}, high={self.high}")
        self.unit = unit

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        ph = np.mod(t * self.f, 1.0)
        span = self.high - self.low
        s = self.low + span * np.where(ph < 0.5, 2 * ph, 2 - 2 * ph)
        sd = np.where(ph < 0.5, 2 * span * self.f, -2 * span * self.f)
        return s, sd, np.zeros_like(t)

    def __repr__(self):
        return f"Triangle(low={self.low}, high={self.high}, frequency={self.f})"
