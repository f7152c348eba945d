"""The fitting problem: one record prepared for output-error least squares (internal).

:class:`Problem` holds the record, its start state (from rest or periodic steady state, with the
warm-up periods), the simulator input for each whole-sample dead time and its fine-grid
interpolation, and the residual with the output offset projected out (variable projection).
:func:`eq_signals` and :func:`path_repeat` give the smoothed signals of the equation-error initial
guesses that every family starts from.
"""

from __future__ import annotations

import numpy as np

from ..errors import IdentificationError
from .analysis import band_limit
from .delay import split_delay
from .upsample import fft_period, shift_fine, upsample

__all__ = ["Problem", "eq_signals", "path_repeat"]


class Problem:
    """one identification record prepared for output-error fitting (internal).

    ``initial``: "rest" (simulated from the zero state, the whole record compared), "periodic"
    (``n_warm`` input periods simulated first, the last period compared with the period average of
    the record) or "warm" (``n_warm`` input periods simulated first, then the whole record,
    compared sample by sample: a periodic record whose output is not periodic, e.g. it creeps).
    ``creep``: None or (time constants [s], drive), see :mod:`.creep`; its gains are projected
    out with the offset."""

    def __init__(self, u, y, dt, *, period=None, initial="rest", skip=0, n_warm=1, creep=None):
        self.u = np.ascontiguousarray(u, dtype=float)
        self.y = np.ascontiguousarray(y, dtype=float)
        self.dt = float(dt)
        self.n = self.u.size
        self.period = period
        self.initial = initial
        self.skip = int(skip)
        self.n_warm = int(n_warm)
        self._cache: dict = {}
        #: estimated sensor-noise RMS of the record [m] (set by the estimator; 0 = unknown)
        self.noise_rms = 0.0
        self.creep = creep
        #: samples simulated before the record's first one ("warm": the warm-up periods)
        self.n_pre = self.n_warm * period if initial == "warm" else 0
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
            elif self.initial == "warm":
                P = self.period
                ext = np.concatenate((np.tile(self.u[:P], self.n_warm + 1), self.u))
                self._cache[key] = ext[P - d: P - d + self.n_pre + self.n]
            else:
                self._cache[key] = np.concatenate((np.full(d, self.u[0]), self.u[: self.n - d]))
        return self._cache[key]

    def held_before(self, d: int) -> float:
        """the input value held before the first sample of ``sim_input(d)`` (what a fractional
        delay shifts in): u[0] from rest, the period's last value in periodic steady state"""
        if self.periodic:
            return float(self.sim_input(d)[self.period - 1])
        if self.initial == "warm":
            return float(self.u[(-d - 1) % self.period])
        return float(self.u[0])

    def record_input(self, d: int) -> np.ndarray:
        """the simulator input for dead time ``d`` at the record's own samples (warm-up excluded)"""
        return self.sim_input(d)[self.n_pre:]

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
            ui = self.sim_input(d)
            if self.periodic and method in ("fft", "sinc"):
                one = fft_period(ui[: self.period], factor)
                reps = ui.size // self.period
                self._cache[key] = np.concatenate((np.tile(one, reps), one[:1]))
            else:
                self._cache[key] = upsample(ui, factor, method=method)
        if f == 0.0:
            return self._cache[key]
        if self.periodic and method in ("fft", "sinc"):
            ui = self.sim_input(d)
            one = fft_period(ui[: self.period], factor, delay=f)
            return np.concatenate((np.tile(one, ui.size // self.period), one[:1]))
        return shift_fine(self._cache[key], f * factor)

    def extract(self, x: np.ndarray) -> np.ndarray:
        """the part of a simulated output comparable with ``target``"""
        if self.periodic:
            return x[-self.period:]
        return x[self.n_pre + self.skip:]

    def creep_regressors(self, x_sim: np.ndarray) -> np.ndarray:
        """(len(target), n_lags): the creep lags on the comparison window, driven by the simulated
        displacement ``x_sim`` or by the (undelayed) input, see :mod:`.creep`"""
        from .creep import lag_bank

        taus, drive = self.creep[:2]
        if drive == "input":
            key = ("creep_input", tuple(taus))
            if key not in self._cache:
                self._cache[key] = self.extract(lag_bank(self.sim_input(0), self.dt, taus))
            return self._cache[key]
        return self.extract(lag_bank(x_sim, self.dt, taus))

    def linear_part(self, x_sim: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(offset [m], creep gains, residual): the linear parameters that best fit the target
        given the simulated displacement ``x_sim`` (weighted least squares)"""
        xe = self.extract(x_sim)
        if not np.all(np.isfinite(xe)):
            return 0.0, np.zeros(len(self.creep[0]) if self.creep else 0), np.full(self.target.size, 1e3 * self.scale)
        if not self.creep:
            off = float(np.sum(self.w2 * (self.target - xe)) / np.sum(self.w2))
            return off, np.zeros(0), self.weights * (xe + off - self.target)
        from scipy.optimize import lsq_linear

        R = self.creep_regressors(x_sim)
        log = len(self.creep) > 2 and self.creep[2] == "log"
        if log:  # one gain on every lag: a logarithmic step response
            R = R.sum(axis=1, keepdims=True)
        A = np.column_stack((np.ones(xe.size), R)) * self.weights[:, None]
        sc = np.max(np.abs(A), axis=0)
        sc[sc == 0] = 1.0
        b = self.weights * (self.target - xe)
        # a creep moves on in the direction of the last input change: gains >= 0 (which also keeps
        # long lags, nearly collinear over a short record, from cancelling each other)
        lo = np.zeros(A.shape[1])
        lo[0] = -np.inf
        theta = lsq_linear(A / sc, b, bounds=(lo, np.inf), method="bvls").x / sc
        r = A @ theta - b
        gains = np.full(len(self.creep[0]), theta[1]) if log else theta[1:]
        return float(theta[0]), gains, r

    def residual(self, x_sim: np.ndarray) -> tuple[np.ndarray, float]:
        """weighted residual with the optimal offset (and creep gains, if any), and that offset [m]"""
        off, _, r = self.linear_part(x_sim)
        return r, off

    def full_prediction(self, x_sim: np.ndarray, offset: float) -> np.ndarray:
        """the simulated output over the whole record (periodic: the steady-state period tiled)"""
        if self.periodic:
            per = x_sim[-self.period:]
            reps = -(-self.n // self.period)
            return np.tile(per, reps)[: self.n] + offset
        return x_sim[self.n_pre:] + offset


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

    u = prob.record_input(d).copy()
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
