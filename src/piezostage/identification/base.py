"""Estimator base class, the identified model and the shared fitting machinery.

Every family (``hfm``, ``bouc-wen``, ``prandtl-ishlinskii``, ``linear``) is an :class:`Estimator`
in the scikit-learn style: ``__init__`` only stores its options, ``fit(u, y, *, dt)`` returns
``self`` and sets the learned attributes ending in ``_`` (``params_``, ``model_``, ``dead_time_``,
``offset_``, ``dynamics_``, ``noise_rms_``, ``metrics_``), ``predict(u)`` is a **free-run
simulation** from rest (never a one-step-ahead prediction: past outputs are not used) and
``score(u, y)`` is the fit percentage (higher is better).

Fitting is output-error least squares on the compiled simulator of the family:

1. the record is checked (one full input cycle at least), its period detected (exact repetition
   of the input), its start classified (at rest, or periodic steady state: then whole input
   periods are simulated first as a warm-up and a start-up transient of the output, if any, is
   excluded), the sensor noise estimated;
2. a data-driven initial guess (equation error on the measured output: static gain, loop width,
   resonance) gives the parameters and the input-output dead time (whole samples);
3. a global stage evaluates Latin-hypercube candidates around the guess and runs short local
   fits from the best few (multi-start), reproducible through ``seed``;
4. a bounded local stage (``scipy.optimize.least_squares``, trust-region reflective) polishes the
   best candidate; the dead time is then re-checked one sample either side;
5. full dynamics only: the dead time becomes a continuous parameter (fractions of a sample) and is
   polished together with the others, within one sample of the whole-sample optimum. An analogue
   I/O lag (amplifier and sensor low-pass filters) is usually a fraction of a sample; rounded to
   whole samples it would be absorbed as extra damping. The simulators delay the input exactly:
   a zero-order-hold input switches at the delayed instant (the RK4 step it falls in is split), a
   smooth input is phase-shifted (periodic records) or interpolated on the integration grid, so
   the residual is continuous in the dead time. Quasi-static (rate-independent) fits keep whole
   samples: there the fitted dead time is not a physical I/O lag but mostly absorbs the
   rate-dependent lag the rate-independent model lacks (on the P-885 record, whose latency is one
   sample, a linear gain fits several samples), and a quasi-static model never feeds a controller
   design. (Simulating a quasi-static model with a fractional dead time interpolates its input
   linearly between the samples.)

The output offset is a linear parameter and is projected out of every residual (variable
projection), so it never slows the search.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ClassVar

import numpy as np

from .._validation import choice, finite_array, integer, real
from ..errors import DataError, IdentificationError, ParameterError
from .data import OUTPUT_UNITS, check_cycles

__all__ = ["Estimator", "IdentifiedModel", "load_model", "evaluate_model", "fit_metrics", "FAMILIES", "DYNAMICS",
           "MODEL_FORMAT", "detect_period", "estimate_noise", "resolve_dynamics"]

FAMILIES = ("hfm", "bouc-wen", "prandtl-ishlinskii", "linear")
DYNAMICS = ("auto", "full", "quasi-static")
MODEL_FORMAT = "piezostage-identified-model"
MODEL_VERSION = 1
#: thresholds of ``dynamics="auto"`` (see :func:`resolve_dynamics`)
QS_FAST = 40.0
QS_RATIO = 1500.0
QS_MIN_FS = 1000.0

_REGISTRY: dict[str, type] = {}


def _register(cls):
    _REGISTRY[cls.family] = cls
    return cls


def _family_class(family: str):
    if not _REGISTRY:
        from . import bouc_wen, hfm, linear, prandtl_ishlinskii  # noqa: F401
    if family not in _REGISTRY:
        raise ParameterError(f"unknown model family {family!r}; known: {', '.join(FAMILIES)}")
    return _REGISTRY[family]


# ------------------------------------------------------------------------------------------------
# metrics and record analysis
# ------------------------------------------------------------------------------------------------
def fit_metrics(y, y_pred) -> dict[str, float]:
    """RMSE [m], NRMSE = RMSE / std(y) [-], fit % = 100 (1 - |y - y_pred| / |y - mean(y)|),
    largest absolute error [m] and the number of samples"""
    y = np.asarray(y, dtype=float)
    e = y - np.asarray(y_pred, dtype=float)
    rmse = float(np.sqrt(np.mean(e * e)))
    sd = float(np.std(y))
    nrmse = rmse / sd if sd > 0 else math.inf
    return {"rmse": rmse, "nrmse": nrmse, "fit_percent": 100.0 * (1.0 - nrmse),
            "max_abs_error": float(np.max(np.abs(e))), "n": int(y.size)}


def detect_period(u, *, rtol: float = 1e-9) -> int | None:
    """the smallest P such that the record holds at least two whole periods and u[k + P] == u[k]
    (to ``rtol`` of the input's range) for every k; None when the input does not repeat"""
    u = np.asarray(u, dtype=float)
    n = u.size
    span = float(u.max() - u.min())
    if n < 8 or not span > 0:
        return None
    tol = rtol * span + 1e-300
    x = (u - u.mean()) / span
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    f = np.fft.rfft(x, nfft)
    ac = np.fft.irfft(f * np.conj(f), nfft)[: n // 2 + 1]
    c2 = np.concatenate(([0.0], np.cumsum(x * x)))
    lags = np.arange(ac.size)
    # mean squared difference between the record and itself shifted by P, for every P
    msd = ((c2[n] - c2[lags]) + c2[n - lags] - 2.0 * ac) / (n - lags)
    cand = np.flatnonzero(msd[2:] < 1e-8) + 2
    for P in cand[:256]:
        P = int(P)
        if 2 * P <= n and np.max(np.abs(u[P:] - u[:-P])) <= tol:
            return P
    return None


def classify_start(u, y, period: int | None) -> tuple[str, int]:
    """("periodic", start-up samples to skip) when the input repeats with ``period``, does not start
    at rest and the output repeats too (apart from a start-up shorter than a quarter period);
    otherwise ("rest", 0): the record is simulated from the zero state"""
    if period is None or starts_at_rest(u):
        return "rest", 0
    skip = startup_transient(y, period)
    if skip > period // 4:
        return "rest", 0
    return "periodic", skip


def warm_periods(period: int, dynamics: str) -> int:
    """input periods simulated before a periodic record: 5 for rate-independent (quasi-static)
    models, whose memory fades with the distance travelled, not with time; for full dynamics at
    least 2000 samples (1 to 5 periods), since the transients decay in time"""
    if dynamics == "quasi-static":
        return 5
    return int(min(5, max(1, math.ceil(2000 / period))))


def starts_at_rest(u, *, tol: float = 0.01) -> bool:
    """the input starts at its minimum (unipolar excitations from rest) or holds its first value
    for the first 1 % of the record (at least 5 samples)"""
    u = np.asarray(u, dtype=float)
    span = float(u.max() - u.min())
    if not span > 0:
        return True
    if u[0] - u.min() <= tol * span:
        return True
    m = max(5, u.size // 100)
    return bool(np.all(np.abs(u[:m] - u[0]) <= 1e-9 * span))


def band_limit(u, dt: float, *, fraction: float = 0.999) -> float:
    """frequency [Hz] below which ``fraction`` of the input's variance lies"""
    x = np.asarray(u, dtype=float)
    x = x - x.mean()
    p = np.abs(np.fft.rfft(x)) ** 2
    p[0] = 0.0
    tot = p.sum()
    if not tot > 0:
        return 0.0
    c = np.cumsum(p) / tot
    k = int(np.searchsorted(c, fraction))
    return float(k / (x.size * dt))


def resolve_dynamics(requested: str, u, dt: float) -> tuple[str, str]:
    """the dynamics to fit and the reason.

    ``auto`` fits the full dynamic model when the record can show the system's dynamics, i.e. when
    its input reaches fs/``QS_FAST`` (the input is fast for its sampling rate), or when the record is
    sampled at ``QS_MIN_FS`` or faster and its input reaches fs/``QS_RATIO``: the inertial and
    damping part of a piezo stage's response grows as (f/f_1)^2, and with the first resonance f_1 at
    a tenth to a twentieth of fs an input at fs/1500 makes it a few 1e-5 of the span, above a
    capacitive sensor's noise floor. Otherwise the record is fitted quasi-statically (hysteresis
    only), which is what a 1 Hz record at 200 Hz (or at 5 kHz) supports.
    """
    requested = choice("dynamics", requested, DYNAMICS)
    fu = band_limit(u, dt)
    fs = 1.0 / dt
    if requested != "auto":
        return requested, f"as requested (highest excited input frequency {fu:.4g} Hz at fs = {fs:.6g} Hz)"
    if fu * QS_FAST >= fs:
        return "full", f"auto: the input excites up to {fu:.4g} Hz >= fs/{QS_FAST:g} = {fs / QS_FAST:.4g} Hz"
    if fs >= QS_MIN_FS and fu * QS_RATIO >= fs:
        return "full", (f"auto: sampled at {fs:.6g} Hz, and the input excites up to {fu:.4g} Hz >= fs/{QS_RATIO:g} = "
                        f"{fs / QS_RATIO:.4g} Hz, enough to show a stage's inertia and damping")
    return "quasi-static", (f"auto: the input excites only up to {fu:.4g} Hz at fs = {fs:.6g} Hz, too slow to show the "
                            "system's dynamics")


def estimate_noise(y, period: int | None = None) -> float:
    """sensor-noise RMS [m]: from the period-to-period scatter of a periodic record (each period's
    mean removed, so slow drift does not count), else from the median absolute third difference"""
    y = np.asarray(y, dtype=float)
    if period is not None and y.size >= 2 * period:
        n = y.size // period
        Y = y[: n * period].reshape(n, period)
        Y = Y - Y.mean(axis=1, keepdims=True)
        dev = Y - Y.mean(axis=0)
        return float(np.sqrt((dev ** 2).sum() / ((n - 1) * period)))
    d3 = np.diff(y, 3)
    if d3.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d3 - np.median(d3))) / math.sqrt(20.0))


def startup_transient(y, period: int) -> int:
    """number of leading samples whose output does not repeat one period later (start-up
    transients of a recorder or of the system), less than one period: where the moving RMS of
    y[k] - y[k + P] first falls below 3x its value between later periods"""
    y = np.asarray(y, dtype=float)
    P = int(period)
    if y.size < 2 * P:
        return 0
    d = y[:P] - y[P:2 * P]
    if y.size >= 3 * P:
        e = y[P:2 * P] - y[2 * P:3 * P]
        ref = 1.4826 * float(np.median(np.abs(e - np.median(e))))
    else:
        ref = math.sqrt(2.0) * estimate_noise(y)
    ref = max(ref, 1e-9 * float(np.std(y))) + 1e-300
    w = max(5, P // 200)
    if P <= w:
        return 0
    c = np.concatenate(([0.0], np.cumsum(d * d)))
    mov = np.sqrt((c[w:] - c[:-w]) / w)
    bad = mov > 3.0 * ref
    if not bad[0]:
        return 0
    if bad.all():
        return P - 1
    return int(np.argmin(bad))


# ------------------------------------------------------------------------------------------------
# the problem: record, warm-up, dead time, residual with projected offset
# ------------------------------------------------------------------------------------------------
class Problem:
    """one identification record prepared for output-error fitting (internal)"""

    def __init__(self, u, y, dt, *, period=None, initial="rest", skip=0, n_warm=1):
        self.u = np.ascontiguousarray(u, dtype=float)
        self.y = np.ascontiguousarray(y, dtype=float)
        self.dt = float(dt)
        self.n = self.u.size
        self.period = period
        self.initial = initial
        self.skip = int(skip)
        self.n_warm = int(n_warm)
        self._cache: dict = {}
        if initial == "periodic":
            P = period
            idx = np.arange(self.n) % P
            mask = np.arange(self.n) >= self.skip
            cnt = np.bincount(idx[mask], minlength=P).astype(float)
            sums = np.bincount(idx[mask], weights=self.y[mask], minlength=P)
            if np.any(cnt == 0):
                raise IdentificationError("the start-up transient covers a whole period; record more periods")
            self.target = sums / cnt
            self.weights = np.sqrt(cnt)
        else:
            self.target = self.y[self.skip:]
            self.weights = np.ones(self.target.size)
        self.w2 = self.weights ** 2
        self.scale = float(np.std(self.target)) or 1.0

    # input fed to the simulator for dead time d (whole samples)
    def sim_input(self, d: int) -> np.ndarray:
        key = ("u", d)
        if key not in self._cache:
            if self.initial == "periodic":
                up = np.roll(self.u[: self.period], d)
                self._cache[key] = np.tile(up, self.n_warm + 1)
            else:
                self._cache[key] = np.concatenate((np.full(d, self.u[0]), self.u[: self.n - d]))
        return self._cache[key]

    def held_before(self, d: int) -> float:
        """the input value held before the first sample of ``sim_input(d)`` (what a fractional
        delay shifts in): u[0] from rest, the period's last value in periodic steady state"""
        if self.periodic:
            return float(self.sim_input(d)[self.period - 1])
        return float(self.u[0])

    @property
    def periodic(self) -> bool:
        return self.initial == "periodic"

    def upsampled(self, delay: float, factor: int, method: str) -> np.ndarray:
        """the simulator input for a dead time of ``delay`` samples (fractional allowed) on a grid
        ``factor`` times finer. Whole-sample delays are cached. A fractional remainder is applied
        exactly (phase shift) for periodic records, otherwise by linear interpolation on the fine
        grid (the value before the record held), so the result is continuous in ``delay``."""
        d, f = split_delay(delay)
        key = ("up", d, factor, method)
        if key not in self._cache:
            from .upsample import upsample

            ui = self.sim_input(d)
            if self.periodic and method in ("fft", "sinc"):
                one = _fft_period(ui[: self.period], factor)
                reps = ui.size // self.period
                self._cache[key] = np.concatenate((np.tile(one, reps), one[:1]))
            else:
                self._cache[key] = upsample(ui, factor, method=method)
        if f == 0.0:
            return self._cache[key]
        if self.periodic and method in ("fft", "sinc"):
            ui = self.sim_input(d)
            one = _fft_period(ui[: self.period], factor, delay=f)
            return np.concatenate((np.tile(one, ui.size // self.period), one[:1]))
        return shift_fine(self._cache[key], f * factor)

    def extract(self, x: np.ndarray) -> np.ndarray:
        """the part of a simulated output comparable with ``target``"""
        if self.periodic:
            return x[-self.period:]
        return x[self.skip:]

    def residual(self, x_sim: np.ndarray) -> tuple[np.ndarray, float]:
        """weighted residual with the optimal offset, and that offset [m]"""
        xe = self.extract(x_sim)
        if not np.all(np.isfinite(xe)):
            return np.full(self.target.size, 1e3 * self.scale), 0.0
        off = float(np.sum(self.w2 * (self.target - xe)) / np.sum(self.w2))
        return self.weights * (xe + off - self.target), off

    def full_prediction(self, x_sim: np.ndarray, offset: float) -> np.ndarray:
        """the simulated output over the whole record (periodic: the steady-state period tiled)"""
        if self.periodic:
            per = x_sim[-self.period:]
            reps = -(-self.n // self.period)
            return np.tile(per, reps)[: self.n] + offset
        return x_sim + offset


def _fft_period(u_period: np.ndarray, factor: int, delay: float = 0.0) -> np.ndarray:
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


def split_delay(delay: float) -> tuple[int, float]:
    """a delay in samples as (whole samples, fraction in [0, 1)); fractions below 1e-9 of a sample
    (rounding of a whole-sample dead time stored in seconds) count as zero"""
    delay = float(delay)
    d = math.floor(delay + 1e-9)
    f = delay - d
    if f < 1e-9:
        f = 0.0
    return max(d, 0), f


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


def delay_input(u: np.ndarray, delay: float, *, periodic: bool = False) -> tuple[np.ndarray, int, float, float]:
    """``u`` delayed by the whole samples of ``delay`` (held at u[0] before; rotated when
    ``periodic``), with (whole samples, remaining fraction, value held before the first sample)"""
    d, f = split_delay(delay)
    d = min(d, u.size)
    if periodic:
        ui = np.roll(u, d) if d > 0 else u
        return ui, d, f, float(ui[-1])
    ui = np.concatenate((np.full(d, u[0]), u[: u.size - d])) if d > 0 else u
    return ui, d, f, float(u[0])


def frac_delay_samples(ui: np.ndarray, f: float, u_before: float) -> np.ndarray:
    """sampled signal delayed by a fraction ``f`` of a sample by linear interpolation between the
    samples (used by rate-independent models, which see the input only at the samples)"""
    if f == 0.0:
        return ui
    prev = np.concatenate(([u_before], ui[:-1]))
    return (1.0 - f) * ui + f * prev


def eq_signals(prob: "Problem", d: int, *, zoh: bool = False, f_band: float | None = None):
    """signals for equation-error initial guesses at dead time ``d``: (u, y, y', y'', periodic),
    y smoothed and its derivatives [m/s, m/s^2] (spectral for periodic records, Savitzky-Golay else);
    with ``zoh`` the input is averaged over the two hold intervals around each sample"""
    dt = prob.dt
    fs = 1.0 / dt
    fb = band_limit(prob.u, dt) if f_band is None else f_band
    if prob.periodic:
        P = prob.period
        u = np.roll(prob.u[:P], d)
        y = prob.target.copy()
        f = np.fft.rfftfreq(P, dt)
        Y = np.fft.rfft(y)
        fc = min(0.45 * fs, max(4.0 * fb, 10.0 * fs / P))
        Y = Y * (f <= fc)
        w = 2j * np.pi * f
        ys = np.fft.irfft(Y, P)
        yd = np.fft.irfft(w * Y, P)
        ydd = np.fft.irfft(w * w * Y, P)
        if zoh:
            u = 0.5 * (u + np.roll(u, 1))
        return u, ys, yd, ydd, True
    from scipy.signal import savgol_filter

    u = prob.sim_input(d).copy()
    y = prob.y
    win = int(fs / (10.0 * max(fb, 1e-9)))
    win = max(7, min(101, win | 1))
    win = min(win, (y.size - 1) | 1 if y.size % 2 == 0 else y.size)
    if win < 5:
        return u, y.copy(), np.gradient(y, dt), np.gradient(np.gradient(y, dt), dt), False
    ys = savgol_filter(y, win, 4 if win > 5 else 3, mode="interp")
    yd = savgol_filter(y, win, 4 if win > 5 else 3, deriv=1, delta=dt, mode="interp")
    ydd = savgol_filter(y, win, 4 if win > 5 else 3, deriv=2, delta=dt, mode="interp")
    if zoh:
        u = 0.5 * (u + np.concatenate((u[:1], u[:-1])))
    return u, ys, yd, ydd, False


def path_repeat(y: np.ndarray, periodic: bool, n: int = 2) -> tuple[np.ndarray, slice]:
    """the path to drive a rate-independent state with (periodic records: repeated ``n`` times, so
    the last copy is in steady state) and the slice of its last copy"""
    if periodic:
        return np.tile(y, n + 1), slice(n * y.size, (n + 1) * y.size)
    return y, slice(0, y.size)


# ------------------------------------------------------------------------------------------------
# parameter vectors for the optimiser
# ------------------------------------------------------------------------------------------------
@dataclass
class ParamSpec:
    """a fitted parameter: name, unit, initial value, bounds, log-scaled or linear with a scale"""

    name: str
    unit: str
    value: float
    lower: float = -math.inf
    upper: float = math.inf
    log: bool = False
    scale: float = 1.0

    def to_z(self, v: float) -> float:
        return math.log(v) if self.log else v / self.scale

    def from_z(self, z: float) -> float:
        return math.exp(z) if self.log else z * self.scale

    def z_bounds(self) -> tuple[float, float]:
        if self.log:
            return (math.log(self.lower) if self.lower > 0 else -math.inf,
                    math.log(self.upper) if math.isfinite(self.upper) else math.inf)
        return self.lower / self.scale, self.upper / self.scale


def _optimise(specs: list[ParamSpec], fun: Callable[[np.ndarray], np.ndarray], *, seed: int, n_global: int,
              n_starts: int, spread: float, max_nfev: int, progress=None, label: str = "",
              profile: tuple[int, np.ndarray] | None = None) -> tuple[np.ndarray, float, dict]:
    """global stage + bounded least squares over the parameters ``specs``; ``fun(values)`` -> residual.

    Global stage: with ``profile = (i, grid)`` a profile over parameter i (the others fitted by a
    short local least squares at every grid value, the best ``n_starts`` kept as starts); otherwise
    ``n_global`` Latin-hypercube candidates within a factor ``spread`` of the guess, the best
    ``n_starts`` kept. Each start gets a short local fit, the best one a full local fit."""
    from scipy.optimize import least_squares
    from scipy.stats import qmc

    lo = np.array([s.z_bounds()[0] for s in specs])
    hi = np.array([s.z_bounds()[1] for s in specs])
    z0 = np.array([s.to_z(min(max(s.value, s.lower), s.upper)) for s in specs])
    eps = 1e-9 * np.maximum(1.0, np.abs(z0))
    z0 = np.clip(z0, np.where(np.isfinite(lo), lo + eps, lo), np.where(np.isfinite(hi), hi - eps, hi))
    n_eval = [0]

    def values(z):
        return np.array([s.from_z(v) for s, v in zip(specs, z)])

    def rfun(z):
        n_eval[0] += 1
        r = fun(values(z))
        return r

    def cost(z):
        r = rfun(z)
        return float(r @ r)

    info: dict = {"n_global": 0, "n_starts": 0}
    starts = [z0]
    if profile is not None and len(specs) > 1:
        i_p, grid = profile
        free = [j for j in range(len(specs)) if j != i_p]
        found = []
        for gi, gv in enumerate(grid):
            zp = specs[i_p].to_z(float(gv))

            def rsub(zf, zp=zp):
                z = np.empty(len(specs))
                z[i_p] = zp
                z[free] = zf
                return rfun(z)

            zf0 = z0[free]
            res = least_squares(rsub, zf0, bounds=(lo[free], hi[free]), method="trf", x_scale="jac",
                                max_nfev=max(5, max_nfev // 20), ftol=1e-10, xtol=1e-10, gtol=1e-10)
            z = np.empty(len(specs))
            z[i_p] = zp
            z[free] = res.x
            found.append((float(res.cost), z))
            if progress is not None:
                progress(0.5 * (gi + 1) / len(grid), f"{label}global stage (profile of {specs[i_p].name})")
        found.sort(key=lambda t: t[0])
        info["n_global"] = len(grid)
        info["global_stage"] = f"profile over {specs[i_p].name} ({len(grid)} values)"
        starts = [z0] + [z for _, z in found[:max(1, n_starts - 1)]]  # the data-driven guess always competes
    elif n_global > 0 and len(specs) > 0:
        width = np.array([math.log(spread) if s.log else (spread - 1.0) * max(abs(v), 1.0) for s, v in zip(specs, z0)])
        sampler = qmc.LatinHypercube(d=len(specs), seed=np.random.default_rng(seed))
        pts = z0 + (2.0 * sampler.random(n_global) - 1.0) * width
        pts = np.clip(pts, np.where(np.isfinite(lo), lo + eps, -1e300), np.where(np.isfinite(hi), hi - eps, 1e300))
        costs = []
        for i, p in enumerate(pts):
            costs.append(cost(p))
            if progress is not None:
                progress(0.3 * (i + 1) / n_global, f"{label}global stage")
        info["n_global"] = n_global
        info["global_stage"] = f"{n_global} Latin-hypercube candidates"
        order = np.argsort(costs)
        c0 = cost(z0)
        starts = [z0] + [pts[i] for i in order[: max(0, n_starts - 1)] if costs[i] < 10 * c0 + 1e-300]
    def inside(z):
        e = 1e-9 * np.maximum(1.0, np.abs(z))
        return np.clip(z, np.where(np.isfinite(lo), lo + e, lo), np.where(np.isfinite(hi), hi - e, hi))

    starts = [inside(z) for z in starts]
    best = None
    for i, zs in enumerate(starts):
        res = least_squares(rfun, zs, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=max(10, max_nfev // 4)
                            if len(starts) > 1 else max_nfev, ftol=1e-15, xtol=1e-15, gtol=1e-15)
        if best is None or res.cost < best.cost:
            best = res
        if progress is not None:
            progress(0.3 + 0.4 * (i + 1) / len(starts), f"{label}multi-start")
    info["n_starts"] = len(starts)
    if len(starts) > 1:
        best = least_squares(rfun, best.x, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=max_nfev,
                             ftol=1e-15, xtol=1e-15, gtol=1e-15)
    if progress is not None:
        progress(1.0, f"{label}local stage")
    info["n_evaluations"] = n_eval[0]
    info["local_status"] = int(best.status)
    info["local_message"] = str(best.message)
    return values(best.x), float(2.0 * best.cost), info


# ------------------------------------------------------------------------------------------------
# the identified model
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class IdentifiedModel:
    """A model identified from a voltage (or force) / displacement record.

    ``params`` is the family's parameter object: a :class:`~piezostage.models.StageParams` for
    ``hfm`` and ``linear`` (usable by the controller design), a
    :class:`~piezostage.models.hysteresis.BoucWenOscillatorParams` for ``bouc-wen`` (with
    ``input_gain`` [N per input unit]) and a :class:`~piezostage.models.hysteresis.PrandtlIshlinskii`
    operator (input unit -> m) for ``prandtl-ishlinskii``.
    """

    family: str
    params: object
    dynamics: str
    """"full" (mass-spring-damper + hysteresis) or "quasi-static" (rate-independent)"""
    dt: float
    """sampling period of the identification record [s]"""
    dead_time: float = 0.0
    """input-output dead time [s]: the model's input is the given (held or smooth) input delayed by
    this time. Fitted continuously (fractions of a sample) for full dynamics; whole samples of
    ``dt`` for quasi-static models"""
    offset: float = 0.0
    """output offset [m]: measured = model displacement + offset"""
    input_unit: str = "V"
    output_unit: str = "m"
    """unit of the output column of the record, used for predictions"""
    u_min: float | None = 0.0
    """lowest input [input unit] (None: unbounded)"""
    u_max: float | None = 7.5
    """highest input [input unit] (None: unbounded)"""
    noise_rms: float = 0.0
    """sensor-noise RMS estimated from the record [m]"""
    input_gain: float = 1.0
    """force per input unit [N/V] (bouc-wen; 1 for force inputs)"""
    hold: str = "zoh"
    """inter-sample input: "zoh" (DAC hold) or "smooth" (band-limited interpolation)"""
    substeps: int = 10
    """integration steps per sample (full dynamics)"""
    metrics: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        choice("family", self.family, FAMILIES)
        choice("dynamics", self.dynamics, ("full", "quasi-static"))
        real("dt", self.dt, positive=True)
        real("dead_time", self.dead_time, nonnegative=True)
        real("offset", self.offset)

    @property
    def dead_time_samples(self) -> float:
        """dead time in samples of ``dt`` (not necessarily whole)"""
        return float(self.dead_time / self.dt)

    @property
    def state_names(self) -> tuple[str, ...]:
        """names (with units) of the state accepted as ``x0`` by :meth:`simulate`"""
        return _family_class(self.family).state_names(self)

    def simulate(self, u, *, dt: float | None = None, x0=None, periodic: bool = False) -> np.ndarray:
        """free-run simulation: the predicted output [m] (offset included) for the input ``u``
        [input unit] sampled at ``dt`` (default: the identification rate), from rest unless ``x0``
        (see :attr:`state_names`) is given. The dead time delays the input (held at u[0] before),
        by any time, not only whole samples: a zero-order-hold input switches ``dead_time`` after
        each sampling instant, a smooth input is interpolated at the delayed times, and a
        quasi-static model sees the input interpolated linearly between the samples, as in fitting.
        ``periodic``: ``u`` holds whole periods (band-limited FFT interpolation between samples for
        smooth-hold models; otherwise windowed sinc; the delay wraps around)."""
        u = np.ascontiguousarray(finite_array("u", u, ndim=1))
        if u.size < 2:
            raise ParameterError(f"u needs at least 2 samples, got {u.size}")
        dt = self.dt if dt is None else real("dt", dt, positive=True)
        names = self.state_names
        if x0 is not None:
            x0 = finite_array("x0", x0, ndim=1)
            if x0.size != len(names):
                raise ParameterError(f"x0 must have {len(names)} entries ({', '.join(names)}), got {x0.size}")
        ud, d, f, before = delay_input(u, self.dead_time / dt, periodic=bool(periodic))
        x = simulate_family(self, ud, dt, d=d, frac=f, u_before=before, x0=x0, periodic=bool(periodic))
        if not np.all(np.isfinite(x)):
            from ..errors import SimulationError

            raise SimulationError("the model's simulation became non-finite; is the input within the identified range?")
        return x + self.offset

    predict = simulate

    def parameters(self) -> dict[str, dict]:
        """the parameters with units: name -> {"value", "unit"}"""
        return _family_class(self.family).params_to_json(self)

    def invariants(self) -> dict[str, float]:
        """the identifiable combinations (issue #3) of this model"""
        return _family_class(self.family).invariants(self)

    def to_dict(self) -> dict:
        out = {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "family": self.family,
            "dynamics": self.dynamics,
            "parameters": self.parameters(),
            "invariants": self.invariants(),
            "dead_time_s": self.dead_time,
            "dead_time_samples": self.dead_time_samples,
            "offset_m": self.offset,
            "input_unit": self.input_unit,
            "output_unit": self.output_unit,
            "input_limits": {"u_min": self.u_min, "u_max": self.u_max, "unit": self.input_unit},
            "noise_rms_m": self.noise_rms,
            "input_gain": self.input_gain,
            "hold": self.hold,
            "substeps": self.substeps,
            "dt_s": self.dt,
            "state_names": list(self.state_names),
            "metrics": self.metrics,
            "provenance": self.provenance,
        }
        return out

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "model") -> "IdentifiedModel":
        if not isinstance(d, dict) or d.get("format") != MODEL_FORMAT:
            raise DataError(f"{source}: not a piezostage model file (missing \"format\": \"{MODEL_FORMAT}\")")
        if d.get("version") != MODEL_VERSION:
            raise DataError(f"{source}: model file version {d.get('version')!r} is not supported (expected {MODEL_VERSION})")
        try:
            family = d["family"]
            if family not in FAMILIES:
                raise DataError(f"{source}: unknown model family {family!r}; known: {', '.join(FAMILIES)}")
            fam = _family_class(family)
            lim = d.get("input_limits", {})
            proto = cls(family=family, params=None, dynamics=d["dynamics"], dt=float(d["dt_s"]),
                        dead_time=float(d["dead_time_s"]), offset=float(d["offset_m"]),
                        input_unit=d["input_unit"], output_unit=d["output_unit"], u_min=lim.get("u_min"),
                        u_max=lim.get("u_max"), noise_rms=float(d["noise_rms_m"]),
                        input_gain=float(d.get("input_gain", 1.0)), hold=d.get("hold", "zoh"),
                        substeps=int(d.get("substeps", 10)), metrics=dict(d.get("metrics", {})),
                        provenance=dict(d.get("provenance", {})))
            params = fam.params_from_json(d["parameters"], proto)
        except DataError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            what = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
            raise DataError(f"{source}: corrupt model file ({what})") from None
        return dataclasses.replace(proto, params=params)

    def save(self, path) -> Path:
        """write the model as JSON, atomically (complete or not at all)"""
        from ..io import write_json

        return write_json(path, self.to_dict())


def evaluate_model(model: IdentifiedModel, u, y, *, dt: float) -> tuple[dict, np.ndarray]:
    """fit metrics of ``model`` on a record, simulated as in fitting: from rest, or in periodic
    steady state (input periods simulated first) when the record's input repeats and does not
    start at rest; a start-up transient of the output is excluded. Returns (metrics, y_pred)."""
    u = np.ascontiguousarray(finite_array("u", u, ndim=1))
    y = np.ascontiguousarray(finite_array("y", y, ndim=1))
    dt = real("dt", dt, positive=True)
    if u.shape != y.shape:
        raise ParameterError(f"u and y must have the same length, got {u.size} and {y.size}")
    period = detect_period(u)
    initial, skip = classify_start(u, y, period)
    n_warm = warm_periods(period, model.dynamics) if initial == "periodic" else 0
    prob = Problem(u, y, dt, period=period, initial=initial, skip=skip, n_warm=n_warm)
    x = simulate_problem(model, prob, model.dead_time / dt)
    yp = prob.full_prediction(x, model.offset)
    m = fit_metrics(y[skip:], yp[skip:])
    m["initial_state"] = initial
    m["skipped_startup_samples"] = int(skip)
    return m, yp


def simulate_family(model: IdentifiedModel, ui: np.ndarray, dt: float, *, d: int, frac: float, u_before: float,
                    x0=None, periodic: bool = False, prob: Problem | None = None) -> np.ndarray:
    """the model's output (offset excluded) for ``ui``, the input delayed by ``d`` whole samples,
    plus ``frac`` of a sample: full dynamics delay the held (or smooth) input in continuous time;
    quasi-static models, which see the input only at the samples, interpolate it linearly"""
    fam = _family_class(model.family)
    if model.dynamics == "quasi-static":
        return fam.simulate_params(model, frac_delay_samples(ui, frac, u_before), dt, x0=x0, periodic=periodic,
                                   prob=prob, d=d)
    return fam.simulate_params(model, ui, dt, x0=x0, periodic=periodic, prob=prob, d=d, frac=frac,
                               u_before=u_before)


def simulate_problem(model: IdentifiedModel, prob: Problem, delay: float) -> np.ndarray:
    """simulate ``model`` (offset excluded) on a problem's simulator input, dead time ``delay`` [samples]"""
    d, f = split_delay(delay)
    return simulate_family(model, prob.sim_input(d), prob.dt, d=d, frac=f, u_before=prob.held_before(d),
                           periodic=prob.periodic, prob=prob)


def load_model(path) -> IdentifiedModel:
    """read a model written by :meth:`IdentifiedModel.save`; a clear :class:`DataError` otherwise"""
    p = Path(path)
    if not p.exists():
        raise DataError(f"model file {str(p)!r} does not exist")
    if p.is_dir():
        raise DataError(f"{p}: is a folder, not a model file")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise DataError(f"{p}: corrupt model file (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{p}: corrupt model file (invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    return IdentifiedModel.from_dict(d, source=str(p))


# ------------------------------------------------------------------------------------------------
# the estimator base class
# ------------------------------------------------------------------------------------------------
class Estimator:
    """Base class of the identification estimators (scikit-learn conventions, see module doc).

    Common options (stored unchanged by ``__init__``):

    * ``dynamics``: "auto", "full" or "quasi-static" (see :func:`resolve_dynamics`);
    * ``input_unit``: "V" (voltage-driven stage, DAC zero-order hold) or "N" (force input);
    * ``output_unit``: unit of predictions written by the CLI (the arrays are always in m);
    * ``max_dead_time``: largest dead time searched [s] (default 10 samples; 0 fixes it at 0);
    * ``u_limits``: (u_min, u_max) input limits for the model (default 0 to 7.5 V for voltage
      inputs, widened to the record's range when it exceeds them; unbounded for forces);
    * ``seed``: seed of the global stage; ``n_global``/``n_starts``: candidates evaluated and
      local fits started; ``max_nfev``: evaluations of the final local fit;
    * ``progress``: callable(fraction, message) or None.
    """

    family: ClassVar[str] = ""
    supports_full: ClassVar[bool] = True
    hold_default: ClassVar[dict] = {"V": "zoh", "N": "smooth"}

    def __init__(self, *, dynamics: str = "auto", input_unit: str = "V", output_unit: str = "m",
                 max_dead_time: float | None = None, u_limits=None, seed: int = 0, n_global: int = 24,
                 n_starts: int = 3, max_nfev: int = 200, progress=None):
        self.dynamics = dynamics
        self.input_unit = input_unit
        self.output_unit = output_unit
        self.max_dead_time = max_dead_time
        self.u_limits = u_limits
        self.seed = seed
        self.n_global = n_global
        self.n_starts = n_starts
        self.max_nfev = max_nfev
        self.progress = progress

    # -- public API ------------------------------------------------------------------------------
    def get_params(self) -> dict:
        """the options given to ``__init__``"""
        import inspect

        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {n: getattr(self, n) for n in names}

    def fit(self, u, y, *, dt: float) -> "Estimator":
        """fit the family to the input ``u`` [V or N] and measured output ``y`` [m] sampled every
        ``dt`` [s]; returns ``self``"""
        u = np.ascontiguousarray(finite_array("u", u, ndim=1))
        y = np.ascontiguousarray(finite_array("y", y, ndim=1))
        dt = real("dt", dt, positive=True)
        if u.shape != y.shape:
            raise ParameterError(f"u and y must have the same length, got {u.size} and {y.size}")
        self._check_options()
        check_cycles(u, dt)
        period = detect_period(u)
        initial, skip = classify_start(u, y, period)
        dyn, why = resolve_dynamics(self.dynamics, u, dt)
        if dyn == "full" and not self.supports_full:
            if self.dynamics == "full":
                raise ParameterError(f"{self.family} is rate-independent: it has no full dynamics; use "
                                     "dynamics='quasi-static' (or 'auto')")
            dyn, why = "quasi-static", f"{self.family} is rate-independent (quasi-static only)"
        n_warm = warm_periods(period, dyn) if initial == "periodic" else 0
        if initial == "periodic" and skip > 0 and y.size >= 3 * period:
            noise = estimate_noise(y[period:], period)  # the start-up transient is not noise
        elif initial == "periodic":
            noise = estimate_noise(y, period)
        else:  # from rest: the first periods are transients, use the third differences
            noise = estimate_noise(y)
        prob = Problem(u, y, dt, period=period, initial=initial, skip=skip, n_warm=n_warm)
        max_d = 10 if self.max_dead_time is None else int(round(real("max_dead_time", self.max_dead_time,
                                                                        nonnegative=True) / dt))
        self._prob = prob
        model, fit_info = self._fit(prob, dyn, max_d)
        x_sim = self._simulate_problem(model, prob, model.dead_time_samples)
        y_full = prob.full_prediction(x_sim, model.offset)
        m_est = fit_metrics(y[skip:], y_full[skip:])
        hold = model.hold
        prov = {
            "identified": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "family": self.family,
            "dynamics": dyn,
            "dynamics_reason": why,
            "method": "output-error least squares on the compiled simulator (multi-start + bounded trust-region)",
            "initial_state": ("periodic steady state: " + f"{n_warm} input period(s) of {period} samples simulated first")
            if initial == "periodic" else "rest (zero state)",
            "period_samples": period,
            "skipped_startup_samples": skip,
            "n_samples": int(u.size),
            "fs_hz": 1.0 / dt,
            "hold": hold,
            "seed": self.seed,
            "options": {k: v for k, v in self.get_params().items() if k != "progress"},
            **fit_info,
        }
        try:
            from .. import __version__

            prov["piezostage_version"] = __version__
        except ImportError:  # pragma: no cover
            pass
        self.model_ = dataclasses.replace(model, noise_rms=noise, metrics={"estimation": m_est},
                                          provenance=prov)
        self.params_ = self.model_.params
        self.dead_time_ = self.model_.dead_time
        self.offset_ = self.model_.offset
        self.dynamics_ = dyn
        self.noise_rms_ = noise
        self.metrics_ = {"estimation": m_est}
        self.y_fit_ = y_full
        del self._prob
        return self

    def predict(self, u, *, dt: float | None = None, x0=None) -> np.ndarray:
        """**free-run simulation** of the fitted model: the predicted output [m] for the input
        ``u`` from rest (or ``x0``); not a one-step-ahead prediction"""
        self._check_fitted()
        return self.model_.simulate(u, dt=dt, x0=x0)

    simulate = predict

    def score(self, u, y, *, dt: float | None = None) -> float:
        """fit percentage 100 (1 - |y - y_sim| / |y - mean(y)|) of the free-run simulation (higher
        is better; 100 is perfect)"""
        y = finite_array("y", y, ndim=1)
        return fit_metrics(y, self.predict(u, dt=dt))["fit_percent"]

    # -- helpers for families ----------------------------------------------------------------------
    def _check_fitted(self):
        if not hasattr(self, "model_"):
            raise IdentificationError(f"this {type(self).__name__} is not fitted yet; call fit(u, y, dt=...) first")

    def _check_options(self):
        choice("dynamics", self.dynamics, DYNAMICS)
        choice("input_unit", self.input_unit, ("V", "N"))
        choice("output_unit", self.output_unit, tuple(OUTPUT_UNITS))
        integer("seed", self.seed, low=0)
        integer("n_global", self.n_global, low=0)
        integer("n_starts", self.n_starts, low=1)
        integer("max_nfev", self.max_nfev, low=1)

    def _limits(self, u) -> tuple[float | None, float | None, str]:
        if self.u_limits is not None:
            lo, hi = (None if v is None else real("u_limits", v) for v in self.u_limits)
            return lo, hi, "given"
        if self.input_unit == "N":
            return None, None, "force input: unbounded"
        lo, hi = 0.0, 7.5
        if u.min() < lo or u.max() > hi:
            return float(min(lo, u.min())), float(max(hi, u.max())), \
                "default 0 to 7.5 V widened to the record's input range"
        return lo, hi, "default 0 to 7.5 V"

    def _report(self, frac, msg):
        if self.progress is not None:
            self.progress(float(min(max(frac, 0.0), 1.0)), msg)

    def _base_model(self, prob, dyn, **kw) -> IdentifiedModel:
        lo, hi, why = self._limits(prob.u)
        return IdentifiedModel(family=self.family, params=None, dynamics=dyn, dt=prob.dt,
                               input_unit=self.input_unit, output_unit=self.output_unit, u_min=lo, u_max=hi,
                               hold=kw.pop("hold", self.hold_default[self.input_unit]), **kw)

    def _simulate_problem(self, model: IdentifiedModel, prob: Problem, delay: float) -> np.ndarray:
        """simulate ``model`` (offset excluded) on the problem's simulator input for a dead time of
        ``delay`` samples"""
        return simulate_problem(model, prob, delay)

    def _run_optimiser(self, specs, fun, *, label="", profile=None):
        return _optimise(specs, fun, seed=self.seed, n_global=self.n_global, n_starts=self.n_starts,
                         spread=3.0, max_nfev=self.max_nfev,
                         progress=(lambda f, m: self._report(0.1 + 0.85 * f, m)) if self.progress else None,
                         label=label, profile=profile)

    def _refine_dead_time(self, specs, vals, cost, resid, d_best: int, max_d: int):
        """the continuous dead time of a full-dynamics fit: a bounded least-squares polish of the
        parameters and the dead time [samples] together, started at the whole-sample optimum
        ``d_best`` (parameters ``vals``, ``cost``) with the dead time within one sample of it (and
        within [0, ``max_d``]). ``resid(values + [delay])`` -> residual. Returns (vals, delay
        [samples], cost, evaluations); the whole-sample optimum is kept if the polish is not better."""
        lo, hi = max(0.0, d_best - 1.0), min(float(max_d), d_best + 1.0)
        if not hi > lo:
            return vals, float(d_best), cost, 0
        for s, v in zip(specs, vals):
            s.value = float(v)
        sp = list(specs) + [ParamSpec("dead_time", "samples", float(d_best), lo, hi, scale=1.0)]
        v2, c2, inf = _optimise(sp, resid, seed=self.seed, n_global=0, n_starts=1, spread=3.0,
                                max_nfev=self.max_nfev)
        if c2 <= cost:
            delay = float(v2[-1])
            if abs(delay - round(delay)) < 1e-6:  # a whole number of samples (to 1e-6 sample)
                delay = float(round(delay))
            return np.asarray(v2[:-1]), delay, c2, int(inf["n_evaluations"])
        return vals, float(d_best), cost, int(inf["n_evaluations"])

    # -- to implement -------------------------------------------------------------------------------
    def _fit(self, prob: Problem, dynamics: str, max_dead: int) -> tuple[IdentifiedModel, dict]:
        raise NotImplementedError

    @classmethod
    def simulate_params(cls, model: IdentifiedModel, u, dt, *, x0=None, periodic=False, prob=None, d=0,
                        frac=0.0, u_before=None) -> np.ndarray:
        """the model's output (offset excluded) for ``u``, the input already delayed by ``d`` whole
        samples; full-dynamics families apply the remaining ``frac`` of a sample themselves
        (``u_before``: the value held before u[0]; ``prob``: the fitting problem, whose cached
        fine-grid inputs are used). Quasi-static models get ``frac`` = 0 (see
        :func:`simulate_family`)."""
        raise NotImplementedError

    @classmethod
    def params_to_json(cls, model: IdentifiedModel) -> dict:
        raise NotImplementedError

    @classmethod
    def params_from_json(cls, d: dict, proto: IdentifiedModel):
        raise NotImplementedError

    @classmethod
    def invariants(cls, model: IdentifiedModel) -> dict:
        return {}

    @classmethod
    def state_names(cls, model: IdentifiedModel) -> tuple[str, ...]:
        return ()
