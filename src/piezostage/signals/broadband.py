"""Broadband excitations for frequency-response measurements: periodic multisines with controlled
phases and crest factor, and the logarithmic chirp. All have exact analytic derivatives (a
multisine is a :class:`~piezostage.signals.library.Sines`; the chirp is a
:class:`~piezostage.signals.library.Chirp`).

A multisine excites the lines k/period of a frequency grid exactly, so a record of whole periods
has no leakage: the per-period spectrum gives the FRF at the excited lines without a window
(``piezostage.analysis.estimate_frf``). Its phases set the crest factor (peak / RMS) for a given
RMS, i.e. how much excitation fits inside the actuator's voltage range:

* ``"random"``: independent uniform phases (seeded); crest factor about 3-4 for many lines;
* ``"schroeder"``: phi_k = -pi k (k - 1) / K (Schroeder 1970), about 1.7 for a flat spectrum;
* ``crest_iterations > 0`` then lowers the crest factor further by the clipping algorithm of Van
  der Ouderaa, Schoukens and Renneboog (IEEE TIM 1988): clip the sampled signal, keep the phases
  of the excited lines of its spectrum, restore their amplitudes; the best iterate is kept
  (typically 1.4-1.6).

Line selection: ``"all"`` lines of the grid, ``"odd"`` the odd harmonics of 1/period only, or
``"random-odd"`` (odd harmonics with one line out of each group of ``group`` consecutive odd
lines left out at random), so that even and left-out lines detect nonlinear distortion
(Pintelon & Schoukens, *System Identification: A Frequency Domain Approach*, §4.3).
``spacing="log"`` keeps about ``n_lines`` lines spaced evenly in log frequency on the grid.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import choice, integer, real
from ..errors import ParameterError
from .base import Signal
from .library import Chirp, Sines, Step

__all__ = ["Multisine", "multisine", "log_chirp", "crest_factor", "FRFExcitation", "PHASES", "LINES"]

PHASES = ("random", "schroeder")
LINES = ("all", "odd", "random-odd")


def crest_factor(x) -> float:
    """peak / RMS of the samples ``x`` about their mean [-]"""
    x = np.asarray(x, dtype=float)
    x = x - x.mean()
    rms = math.sqrt(float(np.mean(x * x)))
    return float(np.max(np.abs(x)) / rms) if rms > 0 else math.inf


class Multisine(Sines):
    """A periodic multisine: ``offset + sum_i a_i sin(2 pi k_i t / period + phi_i)``.

    Attributes beyond :class:`Sines`: ``period`` [s], ``harmonics`` (the integers k_i),
    ``phase_rule`` and the crest factor :meth:`crest` on a sampling grid.

    ``amplitudes`` a_i and ``phases`` phi_i [rad] per harmonic; ``unit`` of the values ("m" or "V").
    """

    def __init__(self, offset, amplitudes, harmonics, phases, *, period: float, unit: str = "", phase_rule: str = ""):
        self.period = real("period", period, positive=True)
        self.harmonics = np.atleast_1d(np.asarray(harmonics, dtype=np.int64))
        super().__init__(offset, amplitudes, self.harmonics / self.period, phases, unit=unit)
        self.phase_rule = phase_rule

    @property
    def rms(self) -> float:
        """RMS about the offset [signal unit]"""
        return float(math.sqrt(0.5 * np.sum(self.amplitudes ** 2)))

    def crest(self, fs: float | None = None) -> float:
        """crest factor of one period sampled at ``fs`` [Hz] (default: 16 samples per period of the
        highest line) [-]"""
        fs = 16.0 * float(self.frequencies.max()) if fs is None else real("fs", fs, positive=True)
        n = max(16, int(round(self.period * fs)))
        return crest_factor(self(np.arange(n) * self.period / n))

    def period_samples(self, n: int, order: int = 0) -> np.ndarray:
        """one period of the signal (``order`` 0) or of its first or second derivative sampled at n
        points (t = j period / n), by an inverse FFT: the same values as :meth:`evaluate` to
        rounding, in O(n log n) instead of one sine per line and sample"""
        n = integer("n", n, low=2)
        if self.harmonics.max() >= n / 2:
            raise ParameterError(f"{n} samples per period cannot carry the line k = {int(self.harmonics.max())}")
        spec = np.zeros(n // 2 + 1, dtype=complex)
        jw = 2j * np.pi * self.harmonics / self.period
        np.add.at(spec, self.harmonics,
                  0.5 * n * self.amplitudes * np.exp(1j * (self.phases - 0.5 * np.pi)) * jw ** order)
        return (self.offset if order == 0 else 0.0) + np.fft.irfft(spec, n)

    def evaluate(self, t):
        """value and derivatives at ``t`` [s]; on a uniform grid whose step divides the period (a
        sampled record) by inverse FFTs of one period, else line by line"""
        t = np.asarray(t, dtype=float)
        if t.ndim == 1 and t.size > 64:
            h = (t[-1] - t[0]) / (t.size - 1)
            n = self.period / h if h > 0 else 0.0
            if (h > 0 and abs(n - round(n)) < 1e-9 * n and 2 * self.harmonics.max() < round(n)
                    and np.max(np.abs(np.diff(t) - h)) < 1e-9 * h and abs(t[0] / h - round(t[0] / h)) < 1e-6):
                n = int(round(n))
                idx = (np.round(t / h).astype(np.int64)) % n
                return tuple(self.period_samples(n, o)[idx] for o in (0, 1, 2))
        return super().evaluate(t)

    def bounds(self) -> tuple[float, float]:
        """(min, max) over one period, sampled at 32 points per period of the highest line"""
        n = max(64, int(32 * self.harmonics.max()))
        v = self(np.arange(n) * self.period / n)
        return float(v.min()), float(v.max())

    def __repr__(self):
        return (f"Multisine(period={self.period!r}, lines={self.harmonics.size}, f={self.frequencies.min():g}-"
                f"{self.frequencies.max():g} Hz, rms={self.rms:.4g}, offset={self.offset!r}, phases={self.phase_rule!r})")


def _harmonics(f_min, f_max, period, lines, spacing, n_lines, group, rng):
    k_lo = max(1, math.ceil(f_min * period - 1e-9))
    k_hi = math.floor(f_max * period + 1e-9)
    k = np.arange(k_lo, k_hi + 1)
    if lines in ("odd", "random-odd"):
        k = k[k % 2 == 1]
    if lines == "random-odd" and k.size >= group:
        keep = np.ones(k.size, dtype=bool)
        for g0 in range(0, k.size - group + 1, group):
            keep[g0 + rng.integers(group)] = False
        k = k[keep]
    if spacing == "log" and n_lines is not None and k.size > n_lines:
        targets = np.geomspace(k[0], k[-1], n_lines)
        idx = np.unique(np.searchsorted(k, targets).clip(0, k.size - 1))
        k = k[idx]
    return k


def _clip_iterations(amp, k, phases, n_iter, n_time):
    """crest-factor reduction by clipping (Van der Ouderaa et al. 1988); returns the best phases"""
    N = n_time
    spec = np.zeros(N // 2 + 1, dtype=complex)

    def signal(ph):
        spec[:] = 0.0
        spec[k] = 0.5 * N * amp * np.exp(1j * (ph - 0.5 * np.pi))   # a sin(w t + ph) = Re(a e^{j(ph - pi/2)} e^{jwt})
        return np.fft.irfft(spec, N)

    best = phases.copy()
    x = signal(best)
    best_cf = np.max(np.abs(x)) / math.sqrt(np.mean(x * x))
    ph = phases.copy()
    for it in range(n_iter):
        x = signal(ph)
        peak = np.max(np.abs(x))
        rms = math.sqrt(np.mean(x * x))
        cf = peak / rms
        if cf < best_cf:
            best_cf, best = cf, ph.copy()
        # clip at a level that moves from 90 % towards the RMS-limited optimum as iterations go on
        level = max(1.05 * rms, (0.9 - 0.2 * it / max(1, n_iter)) * peak)
        X = np.fft.rfft(np.clip(x, -level, level))
        ph = np.angle(X[k]) + 0.5 * np.pi
    return np.mod(best, 2 * np.pi)


def multisine(*, f_min: float, f_max: float, rms: float, period: float, offset: float = 0.0, seed: int = 0,
              unit: str = "", phases: str = "random", lines: str = "all", spacing: str = "linear",
              n_lines: int | None = None, group: int = 3, amplitudes=None, crest_iterations: int = 0,
              fs: float | None = None) -> Multisine:
    """Periodic multisine on the lines k/period in [f_min, f_max], of the given RMS.

    Parameters
    ----------
    f_min, f_max : float
        band [Hz]; the lines are the multiples of 1/period inside it.
    rms : float
        RMS about ``offset`` [signal unit] (the line amplitudes are scaled to it).
    period : float
        period [s]: the frequency resolution is 1/period. For a record sampled at fs, choose
        period * fs integer (whole samples per period, no leakage).
    offset : float
        constant part [signal unit] (e.g. the bias voltage of the operating point).
    seed : int
        seed of the random phases and of the random-odd line selection.
    phases : {"random", "schroeder"}
        phase rule (see the module docstring).
    lines : {"all", "odd", "random-odd"}
        which lines of the grid are excited.
    spacing : {"linear", "log"}
        ``"log"`` keeps about ``n_lines`` lines evenly spaced in log frequency.
    group : int
        random-odd: one odd line of each ``group`` consecutive ones is left out.
    amplitudes : callable or None
        relative amplitude per line as a function of frequency [Hz] (e.g. an inverse plant
        magnitude); default flat.
    crest_iterations : int
        iterations of the crest-factor reduction (0 = off).
    fs : float or None
        sampling rate [Hz] on which the crest factor is minimised (default 16 f_max).

    With the defaults (random phases, all lines, flat) the result equals earlier releases'
    ``multisine`` for the same seed.
    """
    f_min = real("f_min", f_min, positive=True)
    f_max = real("f_max", f_max, positive=True)
    period = real("period", period, positive=True)
    rms = real("rms", rms, positive=True)
    if f_max < f_min:
        raise ParameterError(f"f_max must be >= f_min, got f_min={f_min}, f_max={f_max}")
    choice("phases", phases, PHASES)
    choice("lines", lines, LINES)
    choice("spacing", spacing, ("linear", "log"))
    group = integer("group", group, low=2, high=100)
    crest_iterations = integer("crest_iterations", crest_iterations, low=0, high=10000)
    if spacing == "log":
        if n_lines is None:
            raise ParameterError("spacing='log' needs n_lines (the number of lines to keep)")
        n_lines = integer("n_lines", n_lines, low=1)
    rng = np.random.default_rng(integer("seed", seed))
    if lines == "all" and spacing == "linear":
        k = np.arange(math.ceil(f_min * period), math.floor(f_max * period) + 1)
    else:
        k = _harmonics(f_min, f_max, period, lines, spacing, n_lines, group, rng)
    if k.size == 0:
        raise ParameterError(f"no frequency line k/period in [{f_min}, {f_max}] Hz for period {period} s")
    if phases == "random":
        ph = rng.uniform(0, 2 * np.pi, k.size)
    else:
        j = np.arange(1, k.size + 1)
        ph = np.mod(-np.pi * j * (j - 1) / k.size, 2 * np.pi)
    if amplitudes is None:
        rel = np.ones(k.size)
    else:
        if not callable(amplitudes):
            raise ParameterError(f"amplitudes must be a function of frequency [Hz] or None, got {type(amplitudes).__name__}")
        rel = np.asarray(amplitudes(k / period), dtype=float).reshape(k.size)
        if not (np.all(np.isfinite(rel)) and np.all(rel >= 0) and np.any(rel > 0)):
            raise ParameterError("amplitudes(f) must be finite, >= 0 and not all zero on the lines")
    a = rel * rms * math.sqrt(2.0 / float(np.sum(rel ** 2)))
    if crest_iterations > 0:
        fs_c = 16.0 * f_max if fs is None else real("fs", fs, positive=True)
        n_time = int(round(period * fs_c))
        if n_time < 2 * int(k.max()) + 2:
            raise ParameterError(f"fs = {fs_c:g} Hz gives {n_time} samples per period, too few for the line at "
                                 f"{k.max() / period:g} Hz")
        ph = _clip_iterations(a, k, ph, crest_iterations, n_time)
    rule = phases + (f"+clipping({crest_iterations})" if crest_iterations else "")
    return Multisine(offset, a, k, ph, period=period, unit=unit, phase_rule=rule)


def log_chirp(*, f0: float, f1: float, duration: float, amplitude: float, offset: float = 0.0,
              taper: float = 0.05, unit: str = "") -> Chirp:
    """logarithmic (exponential) sweep from f0 to f1 [Hz] over ``duration`` [s], amplitude
    ``amplitude`` about ``offset``, with raised-cosine fade-in and fade-out over ``taper`` of the
    duration each (0 = none), exact derivatives; zero outside [0, duration] apart from ``offset``

    ``unit``: the unit of the values ("m" or "V").
    """
    return Chirp(amplitude=amplitude, f0=f0, f1=f1, duration=duration, offset=offset, method="exponential",
                 taper=taper, unit=unit)


class FRFExcitation(Signal):
    """A frequency-response experiment about an operating point, as one signal with exact derivatives:

    1. ``[0, ramp)``: a C2 quintic ramp from ``initial`` to the multisine's offset (the bias);
    2. ``[ramp, ramp + erase_time)``: the hysteresis erasure, the bias plus a sinusoid of
       ``erase_frequency`` whose amplitude falls from ``erase`` to zero as (1 - x)^3; it leaves the
       hysteresis state centred on its minor loop at the bias, so that the operating point does not
       drift while the multisine runs (the classic AC demagnetisation; 0 = none);
    3. from ``start = ramp + erase_time`` on: the periodic ``multisine`` (its own t = 0 at ``start``).

    Choose ``ramp`` and ``erase_time`` as whole samples of the record's rate (then ``start`` is one
    too and the multisine part is evaluated by inverse FFTs).
    """

    def __init__(self, multisine: Multisine, *, ramp: float = 0.02, erase: float = 0.0, erase_time: float = 0.1,
                 erase_frequency: float = 300.0, initial: float = 0.0):
        if not isinstance(multisine, Multisine):
            raise ParameterError(f"multisine must be a Multisine, got {type(multisine).__name__}")
        self.multisine = multisine
        self.ramp = real("ramp", ramp, nonnegative=True)
        self.erase = real("erase", erase, nonnegative=True)
        self.erase_time = real("erase_time", erase_time, nonnegative=True) if self.erase > 0 else 0.0
        self.erase_frequency = real("erase_frequency", erase_frequency, positive=True)
        self.initial = real("initial", initial)
        self.start = self.ramp + self.erase_time
        self.unit = multisine.unit
        self._step = Step(final=multisine.offset, initial=self.initial, rise=self.ramp) if self.ramp > 0 else None

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        bias = self.multisine.offset
        out = [np.full_like(t, bias), np.zeros_like(t), np.zeros_like(t)]
        if self._step is not None:
            m = t < self.ramp
            if np.any(m):
                for o, v in zip(out, self._step.evaluate(t[m])):
                    o[m] = v
        if self.erase > 0:
            m = (t >= self.ramp) & (t < self.start)
            if np.any(m):
                te = t[m] - self.ramp
                T = self.erase_time
                x = te / T
                a = self.erase
                env, envd, envdd = a * (1 - x) ** 3, -3 * a * (1 - x) ** 2 / T, 6 * a * (1 - x) / T ** 2
                w = 2 * np.pi * self.erase_frequency
                sn, cs = np.sin(w * te), np.cos(w * te)
                out[0][m] = bias + env * sn
                out[1][m] = envd * sn + env * w * cs
                out[2][m] = envdd * sn + 2 * envd * w * cs - env * w * w * sn
        m = t >= self.start
        if np.any(m):
            for o, v in zip(out, self.multisine.evaluate(t[m] - self.start)):
                o[m] = v
        return tuple(out)

    def __repr__(self):
        return (f"FRFExcitation({self.multisine!r}, ramp={self.ramp}, erase={self.erase}, erase_time={self.erase_time}, "
                f"erase_frequency={self.erase_frequency})")
