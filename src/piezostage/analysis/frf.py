"""Non-parametric frequency response functions from an input/output record (issue 13, item 1).

:func:`estimate_frf` estimates H = Y/U from sampled u and y:

* ``"h1"`` on a record whose input repeats (a multisine): the **exact per-period estimate** on the
  last whole periods, without a window, at the excited lines (the first period dropped when the
  record starts with the excitation). With four periods or more left, the transient under each line (a start-up decay, a drifting operating point, a relaxing hysteresis
  state) is estimated from the non-excited bins of the whole record's DFT and removed
  (:func:`periodic_spectra`), and the noise variance comes from the same bins; with two or three,
  ``H = sum_p Y_p conj(U_p) / sum_p |U_p|^2`` with the first of three periods dropped and the
  noise from the period-to-period scatter. The coherence is signal / (signal + noise) power of one
  period's output (1 without noise; unbiased for few periods). No leakage, no window bias.
* ``"h1"`` on any other record: Welch-averaged H1 = S_uy / S_uu (Hann window, 50 % overlap,
  ``scipy.signal.csd`` / ``welch``) with the ordinary coherence (``scipy.signal.coherence``).
* ``"lpm"``: the local polynomial method (Pintelon, Schoukens et al., MSSP 2010): on the DFT of
  the whole record, around every bin k, Y(k+r) = G(k+r) U(k+r) + T(k+r) with G and the transient
  term T both polynomials of degree ``order`` in r over 2 ``half_width`` + 1 bins, fitted by least
  squares; G(k) is the estimate. The transient (leakage) of a non-periodic record is suppressed
  without a window, at the price of frequency resolution. The coherence reported is
  P_s / (P_s + sigma^2): sigma^2 the residual variance (averaged over neighbouring bins), P_s the
  output power |G|^2 |U|^2 of the window with the estimate's own noise variance removed.

Units: H is output per input in the units of the arrays given (the CLI converts to the record's
units). Frequencies in Hz; DC and the Nyquist frequency are never returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validation import choice, finite_array, integer, real
from ..errors import DataError, ParameterError

__all__ = ["FRF", "estimate_frf", "METHODS"]

METHODS = ("h1", "lpm")
#: bins solved at once by the local polynomial method (bounds its memory to ~20 MB)
_LPM_CHUNK = 8192


@dataclass(frozen=True)
class FRF:
    """A measured frequency response: ``f`` [Hz] (n,), complex ``H`` (n,) output/input, ``coherence``
    (n,) in [0, 1]; ``method`` ("h1-periodic", "h1-welch", "lpm"), ``n_averages`` (periods or
    segments; 1 for lpm), ``resolution`` [Hz] and ``notes`` on what was done.

    ``fs`` [Hz] of the record; ``input_unit``, ``output_unit`` of H's numerator and denominator;
    ``info``: the estimator's settings.
    """

    f: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    method: str
    n_averages: int
    resolution: float
    fs: float
    input_unit: str = ""
    output_unit: str = ""
    notes: tuple = ()
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        from .linearize import freeze_arrays

        freeze_arrays(self, ("f", "H", "coherence"), dtype=None)

    @property
    def mag_db(self) -> np.ndarray:
        """20 log10 |H| [dB of output/input]"""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.H))

    @property
    def phase_deg(self) -> np.ndarray:
        """unwrapped phase [deg], starting within (-180, 180]"""
        return np.degrees(np.unwrap(np.angle(self.H)))

    def scaled(self, factor: float, *, output_unit: str | None = None) -> "FRF":
        """the same FRF with H multiplied by ``factor`` (unit conversion)

        ``output_unit``: the new output unit (default unchanged).
        """
        import dataclasses

        return dataclasses.replace(self, H=self.H * factor, output_unit=self.output_unit if output_unit is None else output_unit)

    def select(self, mask) -> "FRF":
        """the lines where ``mask`` is True"""
        import dataclasses

        m = np.asarray(mask, dtype=bool)
        return dataclasses.replace(self, f=self.f[m], H=self.H[m], coherence=self.coherence[m])

    def columns(self) -> dict[str, np.ndarray]:
        """the ``frf.csv`` columns: f_Hz, mag_dB, phase_deg, coherence"""
        return {"f_Hz": self.f, "mag_dB": self.mag_db, "phase_deg": self.phase_deg, "coherence": self.coherence}

    def to_csv(self, path):
        """write :meth:`columns` as CSV, atomically

        ``path``: the file written.
        """
        from ..io import write_csv

        return write_csv(path, self.columns(), fmt="%.10g")


def _period(u, period):
    """samples per period: given, or detected on the record, or on its last three quarters (a
    record whose excitation starts after a settling ramp, or whose first samples hold the value
    before a delay, still has a periodic tail)"""
    if period is not None:
        return integer("period", period, low=2)
    from ..identification import detect_period

    P = detect_period(u)
    if P is None and u.size >= 64:
        P = detect_period(u[u.size // 4:])
    return P


def periodic_spectra(x, n_periods: int, period: int, lines, *, order: int = 2):
    """Sum over ``n_periods`` periods of the spectrum of ``x`` at the ``lines`` (harmonic numbers of
    the period), with the transient removed, and the noise variance there.

    The DFT of the whole record (n_periods x period samples) carries a periodic signal only on the
    bins n_periods * l; a transient (a drift, the decay of a start-up, a relaxing hysteresis state)
    spreads smoothly over all bins, and noise over all bins evenly. At each line, a polynomial of
    degree ``order`` fitted to the non-excited bins on either side estimates the transient under
    the line, which is subtracted; the fit's residual variance estimates the noise variance of the
    bin (Pintelon, Barbe, Vandersteen and Schoukens, MSSP 2011, "improved (non-)parametric
    identification of dynamic systems excited by periodic signals"). Needs n_periods >= 3.
    Returns (X, noise_var), both of the lines' shape: X = sum_p X_p(l) without the transient.
    """
    M = integer("n_periods", n_periods, low=3)
    P = integer("period", period, low=2)
    x = np.asarray(x, dtype=float)[-M * P:]
    X = np.fft.rfft(x)
    lines = np.asarray(lines, dtype=np.int64)
    nb = X.size
    j = np.concatenate([np.arange(-(M - 1), 0), np.arange(1, M)])          # non-excited neighbours
    V = np.vander(j.astype(float), order + 1, increasing=True)
    pinv = np.linalg.pinv(V)
    out = np.empty(lines.size, dtype=complex)
    var = np.empty(lines.size)
    for i, l in enumerate(lines):
        b = M * int(l)
        idx = b + j
        good = (idx > 0) & (idx < nb)
        if good.sum() > order + 1:
            if good.all():
                c = pinv @ X[idx]
                res = X[idx] - V @ c
            else:
                Vg = V[good]
                c = np.linalg.lstsq(Vg, X[idx[good]], rcond=None)[0]
                res = X[idx[good]] - Vg @ c
            out[i] = X[b] - c[0]
            var[i] = float(np.sum(np.abs(res) ** 2)) / max(1, res.size - (order + 1))
        else:
            out[i] = X[b]
            var[i] = np.nan
    return out, var


def excited_lines(u_period) -> np.ndarray:
    """the harmonic numbers (>= 1) a periodic input excites, from one period of it.

    The excited lines stand above a floor of rounding, quantisation (a DAC's steps repeat every
    period too, so they land on every line) and noise: the threshold sits in the widest gap of at
    least a decade in the sorted line amplitudes; without such a gap every line counts as excited
    (periodic broadband noise)."""
    U = np.abs(np.fft.rfft(np.asarray(u_period, dtype=float)))[1:]
    if U.size == 0 or not U.max() > 0:
        raise DataError("the periodic input excites no frequency line")
    lv = np.log10(np.maximum(U, U.max() * 1e-13))        # exact zeros sit on the rounding floor
    srt = np.sort(lv)
    gaps = np.diff(srt)
    if gaps.size and gaps.max() >= 1.0:
        i = int(np.argmax(gaps))
        thr = 0.5 * (srt[i] + srt[i + 1])
    else:
        thr = -np.inf
    return np.flatnonzero(lv > thr) + 1


def _periodic(u, y, fs, P, drop_first, given=False):
    """per-period estimate on the last whole periods of the record (a leading part shorter than a
    period, e.g. a settling ramp, is not used); with >= 4 periods the transient under each line is
    removed (:func:`periodic_spectra`), with 2 or 3 the first of 3 is dropped instead"""
    n_per = u.size // P
    if n_per < 2:
        raise DataError(f"the record holds {u.size / P:.3g} periods of {P} samples; the per-period estimate needs >= 2")
    # the tail of whole periods over which the input repeats (a period holding the end of a
    # settling part, e.g. one sample of a delayed input, is left out)
    tail = u[u.size - n_per * P:].reshape(-1, P)
    if given:   # a measured input repeats only to its noise: all whole periods count
        same = np.ones(n_per, dtype=bool)
    else:
        same = np.max(np.abs(tail - tail[-1]), axis=1) <= 1e-6 * np.ptp(u)
    n_rep = int(np.argmin(same[::-1])) if not same.all() else n_per
    if n_rep < 2:
        raise DataError(f"the input does not repeat with {P} samples over the last two periods")
    # the first period of a record that starts with the excitation holds the start-up: dropped
    # (when three or more repeat); the transient left in the rest is removed when four or more remain
    first = 1 if (drop_first and n_rep >= 3 and same.all()) else 0
    robust = n_rep - first >= 4
    start = u.size - n_rep * P + first * P
    uu = u[start:].reshape(-1, P)
    m = uu.shape[0]
    k = excited_lines(uu.mean(axis=0))
    if robust:
        Uk, _ = periodic_spectra(u[start:], m, P, k)
        Yk, vy = periodic_spectra(y[start:], m, P, k)
        H = Yk / Uk
        # per period: signal |Y/m|^2 less the noise bias, noise variance vy/m
        sig = np.maximum(np.abs(Yk) ** 2 - vy, 0.0) / m ** 2
        noise = vy / m
    else:
        U = np.fft.rfft(uu, axis=1)
        Y = np.fft.rfft(y[start:].reshape(-1, P), axis=1)
        H = np.sum(Y[:, k] * np.conj(U[:, k]), axis=0) / np.sum(np.abs(U[:, k]) ** 2, axis=0)
        # coherence of one period's output with the input: signal power / (signal + noise power), the
        # noise variance from the period-to-period scatter of the output (unbiased for any number of
        # periods, unlike the magnitude-squared coherence over few averages)
        Yk = Y[:, k]
        Ym = Yk.mean(axis=0)
        noise = np.sum(np.abs(Yk - Ym) ** 2, axis=0) / (m - 1)
        sig = np.maximum(np.abs(Ym) ** 2 - noise / m, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        coh = sig / (sig + noise)
    coh = np.where(np.isfinite(coh), coh, 1.0)
    notes = [f"input periodic with {P} samples ({P / fs:.6g} s); the last {m} whole periods used"
             + ("; the transient under each line removed (local polynomial over the non-excited bins)" if robust else "")
             + ("; the period before them dropped as transient" if first else "")
             + (f"; {start} leading samples not used" if start else "")]
    return k * fs / P, H, coh, m, fs / P, notes


def _welch(u, y, fs, nperseg):
    from scipy import signal

    n = u.size
    if nperseg is None:
        # at least 8 Hann segments with 50 % overlap: n >= 4.5 nperseg
        nperseg = 2 ** int(math.floor(math.log2(max(16, n / 4.5))))
    nperseg = integer("nperseg", nperseg, low=8)
    if nperseg > n:
        raise DataError(f"nperseg = {nperseg} exceeds the record length {n}")
    kw = dict(fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, detrend="constant")
    f, Puy = signal.csd(u, y, **kw)
    _, Puu = signal.welch(u, **kw)
    _, coh = signal.coherence(u, y, **kw)
    ok = (f > 0) & (f < 0.5 * fs) & (Puu > 1e-12 * Puu[1:].max())
    n_seg = 1 + (n - nperseg) // (nperseg - nperseg // 2)
    notes = [f"Welch H1: Hann window, {nperseg} samples per segment, 50 % overlap, {n_seg} segments"]
    return f[ok], Puy[ok] / Puu[ok], np.clip(coh[ok], 0.0, 1.0), n_seg, fs / nperseg, notes


def _lpm(u, y, fs, order, half_width):
    n = u.size
    order = integer("order", order, low=0, high=6)
    n_par = 2 * (order + 1)
    if half_width is None:
        half_width = order + 3           # 2(order + 1) parameters, 2 order + 7 equations per bin
    half_width = integer("half_width", half_width, low=1)
    n_eq = 2 * half_width + 1
    if n_eq <= n_par:
        raise ParameterError(f"lpm needs 2 half_width + 1 > 2 (order + 1) equations, got half_width={half_width}, order={order}")
    U = np.fft.rfft(u - u.mean())
    Y = np.fft.rfft(y - y.mean())
    nb = U.size
    k = np.arange(1 + half_width, nb - half_width)
    if k.size == 0:
        raise DataError(f"the record ({n} samples) is too short for the local polynomial method")
    r = np.arange(-half_width, half_width + 1)
    R = np.vander(r, order + 1, increasing=True).astype(float)          # (n_eq, order+1)
    G = np.empty(k.size, dtype=complex)
    sigma2 = np.empty(k.size)
    g_gain = np.empty(k.size)     # sum |pinv row of G|^2: var(G) = sigma^2 g_gain
    u2 = np.empty(k.size)
    for lo in range(0, k.size, _LPM_CHUNK):     # bounded memory for long records
        kk = k[lo:lo + _LPM_CHUNK]
        idx = kk[:, None] + r[None, :]
        Uw = U[idx]                                                      # (nk, n_eq)
        Yw = Y[idx]
        M = np.concatenate([Uw[:, :, None] * R[None], np.broadcast_to(R, (kk.size,) + R.shape)], axis=2)
        # least squares per bin, columns scaled for conditioning
        colscale = np.sqrt(np.sum(np.abs(M) ** 2, axis=1, keepdims=True))
        colscale[colscale == 0] = 1.0
        pinv = np.linalg.pinv(M / colscale)                             # (nk, n_par, n_eq)
        th = np.einsum("kpe,ke->kp", pinv, Yw) / colscale[:, 0, :]
        resid = Yw - np.einsum("kep,kp->ke", M, th)
        sl = slice(lo, lo + kk.size)
        G[sl] = th[:, 0]
        sigma2[sl] = np.sum(np.abs(resid) ** 2, axis=1) / (n_eq - n_par)
        g_gain[sl] = np.sum(np.abs(pinv[:, 0, :]) ** 2, axis=1) / colscale[:, 0, 0] ** 2
        u2[sl] = np.mean(np.abs(Uw) ** 2, axis=1)
    # the noise is smooth in frequency: its variance averaged over neighbouring bins is far less
    # scattered than one bin's few degrees of freedom
    w = 2 * half_width + 1
    sigma2 = np.convolve(sigma2, np.ones(w), mode="same") / np.convolve(np.ones_like(sigma2), np.ones(w), mode="same")
    var_g = sigma2 * g_gain
    sig = np.maximum(np.abs(G) ** 2 - var_g, 0.0) * u2
    with np.errstate(invalid="ignore", divide="ignore"):
        coh = sig / (sig + sigma2)
    coh = np.where(np.isfinite(coh), coh, 0.0)
    notes = [f"local polynomial method: degree {order} in G and in the transient, {n_eq} bins per fit "
             f"({n_eq * fs / n:.4g} Hz wide), record {n} samples"]
    return k * fs / n, G, coh, 1, fs / n * n_eq, notes


def estimate_frf(u, y, *, fs: float, method: str = "h1", period: int | None = None, nperseg: int | None = None,
                 skip: int = 0, drop_first_period: bool = True, order: int = 2, half_width: int | None = None,
                 input_unit: str = "", output_unit: str = "") -> FRF:
    """Frequency response H = Y/U of a record (see the module docstring).

    Parameters
    ----------
    u, y : array_like
        input and output samples (1-D, one length, finite), in any units: H is y-unit per u-unit.
    fs : float
        sampling rate [Hz].
    method : {"h1", "lpm"}
        "h1" (per-period exact estimate when the input repeats, else Welch) or "lpm".
    period : int or None
        samples per input period; default: detected (exact repetition of u, e.g. a commanded or
        simulated input), None if it does not repeat. Give it for a measured input that repeats only
        to its noise.
    nperseg : int or None
        Welch segment length [samples] (default: 8 or more segments).
    skip : int
        leading samples to drop (e.g. a settling ramp).
    drop_first_period : bool
        periodic records that start with the excitation: drop the first period (the start-up).
    order, half_width : int
        lpm: polynomial degree and bins either side (default ``order + 3``).
    input_unit, output_unit : str
        the units of ``u`` and ``y`` for the FRF's labels and CSV ("" when unknown).
    """
    fs = real("fs", fs, positive=True)
    method = choice("method", method, METHODS)
    u = finite_array("u", u, ndim=1)
    y = finite_array("y", y, ndim=1)
    if u.shape != y.shape:
        raise ParameterError(f"u and y must have one length, got {u.size} and {y.size}")
    skip = integer("skip", skip, low=0)
    if skip >= u.size - 16:
        raise ParameterError(f"skip = {skip} leaves fewer than 16 of the record's {u.size} samples")
    u = u[skip:]
    y = y[skip:]
    if not np.ptp(u) > 0:
        raise DataError("the input is constant: no frequency response can be estimated")
    notes = [f"{skip} leading samples skipped"] if skip else []
    if method == "h1":
        P = _period(u, period)
        if P is not None and u.size // P >= 2:
            f, H, coh, m, res, nt = _periodic(u, y, fs, P, drop_first_period, given=period is not None)
            kind = "h1-periodic"
        else:
            if period is not None:
                raise DataError(f"the record holds {u.size / period:.3g} periods of {period} samples; need >= 2")
            f, H, coh, m, res, nt = _welch(u, y, fs, nperseg)
            kind = "h1-welch"
    else:
        f, H, coh, m, res, nt = _lpm(u, y, fs, order, half_width)
        kind = "lpm"
    return FRF(f=f, H=H, coherence=coh, method=kind, n_averages=int(m), resolution=float(res), fs=fs,
               input_unit=input_unit, output_unit=output_unit, notes=tuple(notes + nt))
