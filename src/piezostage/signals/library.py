"""The signals of the paper and of the field: the seed's two excitations, biased sinusoids, the
multi-frequency reference, multisine, chirp, step and triangle, each with analytic derivatives.

Excitations (``seed_sine``, ``seed_multi``) are DAC voltages in V; references are displacements in m.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import integer, real
from ..errors import ParameterError
from .base import Signal

__all__ = [
    "Constant",
    "Sines",
    "Chirp",
    "Step",
    "Triangle",
    "seed_sine",
    "seed_multi",
    "sine_reference",
    "multi_reference",
    "transient_reference",
    "multisine",
]


class Constant(Signal):
    """s(t) = value"""

    def __init__(self, value: float, unit: str = ""):
        self.value = real("value", value)
        self.unit = unit

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        return np.full_like(t, self.value), np.zeros_like(t), np.zeros_like(t)

    def __repr__(self):
        return f"Constant({self.value!r})"


class Sines(Signal):
    """s(t) = offset + sum_i a_i sin(2 pi f_i t + phi_i)"""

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


def seed_sine() -> Sines:
    """the seed's sinusoidal excitation u_X = 1 - sin(10 pi t + pi/2) V (5 Hz, 0 to 2 V)"""
    s = Sines(1.0, [-1.0], [5.0], [math.pi / 2], unit="V")
    s.name = "seed-sine"
    return s


def seed_multi() -> Sines:
    """the seed's multi-frequency excitation u_X = 3 - 1.8 sin(40 pi t + pi/2) - 1.2 sin(32 pi t + pi/2) V"""
    s = Sines(3.0, [-1.8, -1.2], [20.0, 16.0], [math.pi / 2, math.pi / 2], unit="V")
    s.name = "seed-multi"
    return s


def sine_reference(frequency: float, *, span: float = 20e-6, bias: float = 10e-6, phase: float = 0.0) -> Sines:
    """biased sinusoid x_d = bias + (span/2)(1 - cos(2 pi f t + phase)) [m] (METHOD §6.1)"""
    f = real("frequency", frequency, positive=True)
    span = real("span", span, positive=True)
    bias = real("bias", bias)
    s = Sines(bias + span / 2, [-span / 2], [f], [math.pi / 2 + phase], unit="m")
    s.name = f"sine-{f:g}hz"
    return s


def multi_reference(*, amplitude: float = 5e-6, bias: float = 10e-6) -> Sines:
    """multi-frequency reference x_d = bias + A [3 - 1.8 cos(2 pi 20 t) - 1.2 cos(2 pi 16 t)] [m] (METHOD §6.1)"""
    a = real("amplitude", amplitude, positive=True)
    b = real("bias", bias)
    s = Sines(b + 3 * a, [-1.8 * a, -1.2 * a], [20.0, 16.0], [math.pi / 2, math.pi / 2], unit="m")
    s.name = "multi"
    return s


def transient_reference(*, mean: float = 20e-6, amplitude: float = 10e-6, frequency: float = 10.0) -> Sines:
    """finite-time transient test reference x_d = 20 um + 10 um sin(2 pi 10 t) (METHOD §6.1)"""
    s = Sines(real("mean", mean), [real("amplitude", amplitude)], [real("frequency", frequency, positive=True)], [0.0], unit="m")
    s.name = "transient"
    return s


def multisine(*, f_min: float, f_max: float, rms: float, period: float, offset: float = 0.0,
              seed: int = 0, unit: str = "") -> Sines:
    """random-phase multisine: all lines k/period in [f_min, f_max] with equal amplitude, given RMS"""
    f_min = real("f_min", f_min, positive=True)
    f_max = real("f_max", f_max, positive=True)
    period = real("period", period, positive=True)
    rms = real("rms", rms, positive=True)
    if f_max < f_min:
        raise ParameterError(f"f_max must be >= f_min, got f_min={f_min}, f_max={f_max}")
    k = np.arange(math.ceil(f_min * period), math.floor(f_max * period) + 1)
    if k.size == 0:
        raise ParameterError(f"no frequency line k/period in [{f_min}, {f_max}] Hz for period {period} s")
    rng = np.random.default_rng(integer("seed", seed))
    a = np.full(k.size, rms * math.sqrt(2.0 / k.size))
    return Sines(offset, a, k / period, rng.uniform(0, 2 * np.pi, k.size), unit=unit)


class Chirp(Signal):
    """s(t) = offset + a sin(phi(t)), linear (f0 + (f1-f0) t/T) or exponential frequency sweep over T"""

    def __init__(self, *, amplitude: float, f0: float, f1: float, duration: float, offset: float = 0.0,
                 method: str = "linear", unit: str = ""):
        self.a = real("amplitude", amplitude)
        self.f0 = real("f0", f0, positive=True)
        self.f1 = real("f1", f1, positive=True)
        self.T = real("duration", duration, positive=True)
        self.offset = real("offset", offset)
        if method not in ("linear", "exponential"):
            raise ParameterError(f"method must be 'linear' or 'exponential', got {method!r}")
        self.method = method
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

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        ph, w, wd = self._phase(t)
        sn, cs = np.sin(ph), np.cos(ph)
        return self.offset + self.a * sn, self.a * w * cs, self.a * (wd * cs - w * w * sn)

    def __repr__(self):
        return f"Chirp(amplitude={self.a}, f0={self.f0}, f1={self.f1}, duration={self.T}, method={self.method!r})"


class Step(Signal):
    """step from ``initial`` to ``final`` at ``t0``; with ``rise > 0`` a C2 quintic ramp over ``rise`` seconds
    (finite derivatives), with ``rise = 0`` an ideal step (derivatives zero almost everywhere)"""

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
    corners, where it is undefined and reported as 0)"""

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
