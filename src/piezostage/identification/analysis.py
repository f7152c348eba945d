"""Record analysis for identification: fit metrics, input period, start state, noise, dynamics.

Functions of the measured record alone (no model): what :class:`~.base.Estimator.fit` and
:func:`~.model.evaluate_model` decide before simulating anything.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import choice

__all__ = ["fit_metrics", "detect_period", "classify_start", "warm_periods", "starts_at_rest", "band_limit",
           "resolve_dynamics", "estimate_noise", "startup_transient", "DYNAMICS", "QS_FAST", "QS_RATIO",
           "QS_MIN_FS"]

DYNAMICS = ("auto", "full", "quasi-static")
#: thresholds of ``dynamics="auto"`` (see :func:`resolve_dynamics`)
QS_FAST = 40.0
QS_RATIO = 1500.0
QS_MIN_FS = 1000.0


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

    ``requested``: "auto", "full" or "quasi-static"; ``u`` the input, ``dt`` [s] its sample period.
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
    mean removed, so slow drift does not count), else from the median absolute third difference

    ``y``: the measured output [m]; ``period``: its period in samples when periodic.
    """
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
