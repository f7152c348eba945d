"""Raster scans (AFM, confocal): a triangle fast axis with smoothed turnarounds, a slow axis as a
staircase or a ramp, all with exact derivatives; and the image-region metrics of a scan.

Time origin: t = 0 is the middle of the fast axis's lower turnaround (the scan at rest at its lower
end), so a line period T = 1/line_rate is the trace (rising half, [0, T/2)) then the retrace
(falling half, [T/2, T)), and the reference is mirror-symmetric: r(T - t) = r(t). The slow axis
steps (staircase) or moves (ramp) once per line period, up over ``lines`` lines and back down over
the next ``lines``, so the two-axis scan repeats every 2 lines/line_rate.

References are displacements in m, rates in Hz.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import choice, finite_array, integer, real
from ..errors import ParameterError
from .base import Signal

__all__ = ["ScanTriangle", "Staircase", "Raster", "raster_reference", "raster_from_spec", "image_mask", "raster_metrics",
           "DEFAULT_IMAGE", "DEFAULT_TURNAROUND"]

#: share of each line (trace or retrace) that is the image: its central part in time
DEFAULT_IMAGE = 0.8
#: share of each half period spent turning around (centred on the turning points)
DEFAULT_TURNAROUND = 0.15


class ScanTriangle(Signal):
    """Triangle between ``low`` and ``high`` [m] at ``frequency`` [Hz] with smooth turnarounds.

    Each half period is a constant-velocity segment and two half turnarounds; a turnaround takes
    ``turnaround`` x T/2 (0 < turnaround <= 1), centred on the turning point, with the velocity
    v cos(pi s) (s from 0 to 1 across it): acceleration continuous and zero where it joins the
    straight segment, peak v pi / T_turn at the turning point. Starts at ``low`` at rest (t = 0 is
    the middle of the lower turnaround) and rises. ``turnaround = 1`` is a pure cosine.

    ``unit``: the unit of the values ("m").
    """

    def __init__(self, *, low: float, high: float, frequency: float, turnaround: float = DEFAULT_TURNAROUND,
                 unit: str = "m"):
        self.low = real("low", low)
        self.high = real("high", high)
        if not self.high > self.low:
            raise ParameterError(f"high must be > low, got low={self.low!r}, high={self.high!r}")
        self.f = real("frequency", frequency, positive=True)
        self.turnaround = real("turnaround", turnaround, positive=True, high=1.0)
        self.unit = unit
        half = 0.5 / self.f
        self._tt = self.turnaround * half
        self._tl = half - self._tt
        #: speed of the straight segments [unit/s]
        self.speed = (self.high - self.low) / (self._tl + 2.0 * self._tt / math.pi)

    @property
    def period(self) -> float:
        """[s]"""
        return 1.0 / self.f

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        T = 1.0 / self.f
        half, tt, v = 0.5 * T, self._tt, self.speed
        phi = np.mod(t, T)
        rising = phi < half
        psi = np.where(rising, phi, T - phi)           # position in the rising half (mirror)
        sign = np.where(rising, 1.0, -1.0)
        bump = v * tt / math.pi                          # excursion of a half turnaround
        lo_turn = psi < 0.5 * tt
        hi_turn = psi > half - 0.5 * tt
        s_lo = psi / tt + 0.5                            # s in [0.5, 1) in the lower turnaround
        s_hi = (psi - half + 0.5 * tt) / tt              # s in (0, 0.5] in the upper one
        a_peak = v * math.pi / tt
        pos = np.where(lo_turn, self.low + bump * (1.0 - np.sin(np.pi * s_lo)),
                       np.where(hi_turn, self.high - bump * (1.0 - np.sin(np.pi * s_hi)),
                                self.low + bump + v * (psi - 0.5 * tt)))
        vel = np.where(lo_turn, -v * np.cos(np.pi * s_lo), np.where(hi_turn, v * np.cos(np.pi * s_hi), v))
        acc = np.where(lo_turn, a_peak * np.sin(np.pi * s_lo), np.where(hi_turn, -a_peak * np.sin(np.pi * s_hi), 0.0))
        return pos, sign * vel, acc

    def __repr__(self):
        return (f"ScanTriangle(low={self.low!r}, high={self.high!r}, frequency={self.f!r}, "
                f"turnaround={self.turnaround!r})")


class Staircase(Signal):
    """``levels`` equally spaced levels from ``low`` to ``high`` [m], one per ``step_period`` [s], up
    then back down (period 2 levels step_period); each step is a C2 quintic of ``rise`` [s] centred
    on the boundary between two periods (t = m step_period), exact derivatives.

    ``unit``: the unit of the values ("m").
    """

    def __init__(self, *, low: float, high: float, levels: int, step_period: float, rise: float, unit: str = "m"):
        self.low = real("low", low)
        self.high = real("high", high)
        if not self.high > self.low:
            raise ParameterError(f"high must be > low, got low={self.low!r}, high={self.high!r}")
        self.levels = integer("levels", levels, low=2)
        self.step_period = real("step_period", step_period, positive=True)
        self.rise = real("rise", rise, positive=True, high=self.step_period)
        self.unit = unit

    @property
    def period(self) -> float:
        """[s]"""
        return 2 * self.levels * self.step_period

    def _level(self, n):
        n = np.mod(n, 2 * self.levels)
        return np.where(n < self.levels, n, 2 * self.levels - 1 - n).astype(float)

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        Tp, rise = self.step_period, self.rise
        height = (self.high - self.low) / (self.levels - 1)
        m = np.floor(t / Tp + 0.5)                       # the nearest boundary
        tau = t - m * Tp
        before, after = self._level(m - 1), self._level(m)
        d = (after - before) * height
        x = np.clip((tau + 0.5 * rise) / rise, 0.0, 1.0)
        inside = np.abs(tau) < 0.5 * rise
        base = self.low + before * height
        s = base + d * x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)
        sd = np.where(inside, d * 30.0 * x * x * (1.0 - x) ** 2 / rise, 0.0)
        sdd = np.where(inside, d * 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / rise ** 2, 0.0)
        return s, sd, sdd

    def __repr__(self):
        return (f"Staircase(low={self.low!r}, high={self.high!r}, levels={self.levels}, "
                f"step_period={self.step_period!r}, rise={self.rise!r})")


class Raster:
    """A two-axis raster scan: ``fast`` (x, :class:`ScanTriangle`) and ``slow`` (y, :class:`Staircase`
    or a slow :class:`ScanTriangle` for a ramp) with the metrics' ``image`` share of each line.

    ``lines``: image lines per frame; ``name``: a label for reports.
    """

    def __init__(self, fast: ScanTriangle, slow: Signal, *, lines: int, image: float = DEFAULT_IMAGE, name: str = ""):
        self.fast, self.slow = fast, slow
        self.lines = integer("lines", lines, low=2)
        self.image = real("image", image, positive=True, high=1.0)
        self.name = name or f"raster-{fast.f:g}hz"

    @property
    def line_rate(self) -> float:
        """[Hz] (one trace and one retrace per line period)"""
        return self.fast.f

    @property
    def period(self) -> float:
        """[s] of the fast axis (what a learning trial repeats)"""
        return self.fast.period

    @property
    def frame_period(self) -> float:
        """[s] of the two-axis scan (up and down the slow axis)"""
        return 2 * self.lines * self.fast.period

    def axes(self) -> dict:
        """{"x": fast, "y": slow}: the per-axis references of ``simulate(axis=("x", "y"))``"""
        return {"x": self.fast, "y": self.slow}

    def metrics(self, t, x, *, r=None, t_start: float = 0.0) -> dict:
        """:func:`raster_metrics` of the fast axis's displacement ``x`` [m] (``r`` default: the reference)

        ``t`` sample times [s]; ``t_start`` [s]: whole lines from this time on are evaluated.
        """
        t = finite_array("t", t, ndim=1)
        return raster_metrics(t, self.fast(t) if r is None else r, x, line_rate=self.line_rate, image=self.image,
                              t_start=t_start)

    def __repr__(self):
        return f"Raster(fast={self.fast!r}, slow={self.slow!r}, lines={self.lines}, image={self.image!r})"


def raster_reference(line_rate: float, *, range: float = 30e-6, offset: float = 5e-6, lines: int = 64,
                     slow: str = "staircase", slow_range: float | None = None, slow_offset: float | None = None,
                     turnaround: float = DEFAULT_TURNAROUND, image: float = DEFAULT_IMAGE) -> Raster:
    """A raster scan: fast axis ``offset`` .. ``offset + range`` [m] at ``line_rate`` [Hz] (1-200 Hz),
    slow axis over ``lines`` lines of ``slow_range`` from ``slow_offset`` (default: those of the fast
    axis) as a ``"staircase"`` (one step per line, during the lower turnaround) or a ``"ramp"``
    (constant speed, turning round within one line); ``image`` is the central share of each line
    that the metrics read."""
    rate = real("line_rate", line_rate, low=1.0, high=200.0)
    span = real("range", range, positive=True)
    low = real("offset", offset)
    lines = integer("lines", lines, low=2, high=100_000)
    kind = choice("slow", slow, ("staircase", "ramp"))
    s_span = span if slow_range is None else real("slow_range", slow_range, positive=True)
    s_low = low if slow_offset is None else real("slow_offset", slow_offset)
    fast = ScanTriangle(low=low, high=low + span, frequency=rate, turnaround=turnaround)
    if kind == "staircase":
        slow_sig = Staircase(low=s_low, high=s_low + s_span, levels=lines, step_period=1.0 / rate,
                             rise=fast.turnaround * 0.5 / rate)
    else:
        slow_sig = ScanTriangle(low=s_low, high=s_low + s_span, frequency=rate / (2 * lines),
                                turnaround=min(1.0, 1.0 / lines))
    return Raster(fast, slow_sig, lines=lines, image=image, name=f"raster-{rate:g}hz")


#: the keys of a raster spelling and their conversion to ``raster_reference`` keywords (um -> m)
_SPEC_KEYS = {"range": ("range", 1e-6), "offset": ("offset", 1e-6), "lines": ("lines", None),
              "slow": ("slow", str), "slow_range": ("slow_range", 1e-6), "slow_offset": ("slow_offset", 1e-6),
              "turnaround": ("turnaround", 1.0), "image": ("image", 1.0)}
RASTER_SPEC_HELP = ("raster:RATE[,range=UM,offset=UM,lines=N,slow=staircase|ramp,slow_range=UM,slow_offset=UM,"
                    "turnaround=SHARE,image=SHARE] (line rate in Hz; default range=30, offset=5, lines=64)")


def raster_from_spec(spec: str) -> Raster:
    """the :class:`Raster` of a text spelling ``raster:50,range=30,lines=64`` (see ``RASTER_SPEC_HELP``;
    lengths in um); a bad spelling is a :class:`ParameterError` naming the item

    ``spec``: the text, e.g. ``raster:50,range=30``.
    """
    name, _, rest = str(spec).strip().partition(":")
    if name.strip().lower() != "raster" or not rest.strip():
        raise ParameterError(f"a raster is spelled {RASTER_SPEC_HELP}, got {spec!r}")
    items = [i.strip() for i in rest.split(",")]
    try:
        rate = float(items[0])
    except ValueError:
        raise ParameterError(f"raster {spec!r}: the line rate must be a number [Hz], got {items[0]!r}") from None
    kw = {}
    for item in items[1:]:
        key, eq, val = item.partition("=")
        key = key.strip().lower()
        if not eq or key not in _SPEC_KEYS:
            raise ParameterError(f"raster {spec!r}: unknown item {item!r}; keys: {', '.join(_SPEC_KEYS)}")
        arg, conv = _SPEC_KEYS[key]
        if conv is str:
            kw[arg] = val.strip()
            continue
        try:
            v = float(val) if conv is not None else int(val)
        except ValueError:
            raise ParameterError(f"raster {spec!r}: {key} must be a number, got {val.strip()!r}") from None
        kw[arg] = v * conv if conv is not None else v
    return raster_reference(rate, **kw)


def image_mask(t, *, line_rate: float, image: float = DEFAULT_IMAGE) -> np.ndarray:
    """True where ``t`` [s] lies in the image region: the central ``image`` share (in time) of each
    trace and each retrace of a scan at ``line_rate`` [Hz] whose t = 0 is a lower turning point"""
    t = np.asarray(t, dtype=float)
    rate = real("line_rate", line_rate, positive=True)
    image = real("image", image, positive=True, high=1.0)
    h = np.mod(t * rate * 2.0, 1.0)                      # position within the half period, 0..1
    return np.abs(h - 0.5) <= 0.5 * image + 1e-12


def raster_metrics(t, r, x, *, line_rate: float, image: float = DEFAULT_IMAGE, t_start: float = 0.0) -> dict:
    """Image-region metrics of a fast-axis scan (t = 0 a lower turning point; see the module).

    ``t`` (n,) uniform sample times [s] with a whole number of samples per line; ``r`` reference and
    ``x`` displacement (n,) [m]. Over the whole lines from ``t_start`` on, in the image region
    (:func:`image_mask`), in per mille of the scan range (max - min of ``r`` over those lines) and in nm:

    * ``e_rms``/``e_max``: the tracking error x - r;
    * ``line_dev_rms``: line-to-line deviation, the RMS of each trace's (and retrace's) error
      profile minus the mean profile (the image distortion that differs from line to line);
    * ``trace_retrace_rms``: RMS of x(trace) - x(retrace) at the same commanded position (sample k
      against N - k of each line of N samples): the mismatch between the two images.

    ``line_rate``: lines per second of the fast axis [Hz] (one line = half a triangle period).
    """
    t = finite_array("t", t, ndim=1)
    n = t.shape[0]
    r = finite_array("r", r, ndim=1)
    x = finite_array("x", x, ndim=1)
    if r.shape[0] != n or x.shape[0] != n:
        raise ParameterError(f"r and x must have {n} samples like t, got {r.shape[0]} and {x.shape[0]}")
    rate = real("line_rate", line_rate, positive=True)
    if n < 2:
        raise ParameterError("raster metrics need at least two samples")
    dt = float(t[1] - t[0])
    per_line = 1.0 / (rate * dt)
    N = int(round(per_line))
    if N < 8 or abs(per_line - N) > 1e-6 * per_line or N % 2:
        raise ParameterError(f"a line must hold an even whole number (>= 8) of samples: 1/(line_rate*dt) = {per_line:.6g}")
    # whole lines from the first line start (t = m / line_rate) at or after t_start
    i0 = int(round(t[0] / dt))                           # global sample index of t[0]
    if abs(t[0] / dt - i0) > 1e-6:
        raise ParameterError(f"t must lie on the grid k dt (t = 0 a lower turning point), got t[0] = {t[0]!r}")
    first = max(int(math.ceil(real("t_start", t_start) / dt - 1e-6)), i0)
    k0 = -(-first // N) * N - i0
    n_lines = (n - k0) // N
    if n_lines < 1:
        raise ParameterError(f"the record holds no whole line of {N} samples after t_start = {t_start:g} s")
    sl = slice(k0, k0 + n_lines * N)
    R = r[sl].reshape(n_lines, N)
    X = x[sl].reshape(n_lines, N)
    mask = image_mask(np.arange(N) / (N * rate), line_rate=rate, image=image)
    E = (X - R)[:, mask]
    span = float(R.max() - R.min())
    if not span > 0:
        raise ParameterError("the reference is constant over the scan: per mille errors are undefined")
    dev = E - E.mean(axis=0)
    k = np.flatnonzero(mask[: N // 2 + 1])
    k = k[(k > 0) & (k < N // 2)]
    mis = X[:, k] - X[:, N - k]

    def both(name, v_m):
        return {f"{name}_permille": v_m / span * 1e3, f"{name}_nm": v_m * 1e9}

    rms = lambda a: math.sqrt(float(np.mean(a * a))) if a.size else 0.0  # noqa: E731
    out = {"range_um": span * 1e6, "lines": n_lines, "image": float(image), "samples_per_line": N}
    out.update(both("e_rms", rms(E)))
    out.update(both("e_max", float(np.max(np.abs(E)))))
    out.update(both("line_dev_rms", rms(dev) if n_lines > 1 else 0.0))
    out.update(both("trace_retrace_rms", rms(mis)))
    return out
