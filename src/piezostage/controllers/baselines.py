"""Design of the baselines of METHOD §5: B1 PID + model feedforward, B2 conventional SMC, B3 SMC with
inverse Prandtl-Ishlinskii feedforward.

Every design function takes the model the way the AISMC design does (ARCHITECTURE "Models for
design", :func:`piezostage.controllers.design.design_model`): a :class:`~piezostage.StageParams`
(nominal model; the METHOD default chain of one-sample delay, 3 kHz amplifier and 10 kHz sensor is
assumed), a :class:`~piezostage.Stage` (its ``nominal_params(axis)`` and its ``realism`` as
design-time knowledge of delay, amplifier and sensor lag and noise; B1 also uses its second mode),
or an identified model (``.params``, ``.dead_time`` [s] of the analogue chain on top of the
one-sample computation delay, ``.noise_rms`` [m]; a quasi-static model is refused).

B1 tuning (:func:`design_pid`): maximise K_I subject to gain margin >= 6 dB, phase margin >= 45 deg
and peak sensitivity M_s <= 2 on the linearised sampled loop: amplifier, mechanics + second mode,
sensor, zero-order hold (exact ``control.c2d``) and the whole-sample delays (an identified lag that
is not a whole number of samples is represented as in the AISMC design: the rest as a first-order
lag). Margins use the exact discrete frequency response. The hysteresis makes the small-signal stiffness depend on
the amplitude (METHOD §1.3 P3), between k (z saturated) and k + 2 beta0 sigma0 (just after a
reversal); the constraints are enforced at k, k + beta0 sigma0 and k + 2 beta0 sigma0 together.
By default K_P = K_D = 0 as METHOD reports; ``kp=None`` / ``kd=None`` include them in the search.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .._validation import integer, real
from ..errors import DesignError, ParameterError
from ..models.params import StageParams
from ..models.twin import Stage
from ._common import notch_coefficients
from .design import design_model
from .pid import PIDGains
from .smc import SMCGains, SMCPIGains

__all__ = ["design_pid", "design_smc", "design_smc_pi", "pid_margins", "DesignPlant", "design_plant",
           "smc_defaults", "span_of"]

#: METHOD §3.8: the loop lag of the paper's setup at 20 kHz, for which f_s = 400 Hz is specified [s]
TAU_LOOP_REF = 145e-6
SURFACE_HZ = 400.0
OBSERVER_HZ = 2000.0
#: p_o T_s of the METHOD default (2 pi 2000 rad/s at 20 kHz)
OBSERVER_POLE_TS = 2 * math.pi * OBSERVER_HZ / 20e3


# ------------------------------------------------------------------------------------------------
# the design-time knowledge of the plant
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, kw_only=True)
class DesignPlant:
    """What a baseline design knows about the plant at the design rate (SI units).

    Built by :func:`design_plant` on top of the AISMC design's interpretation of the model
    (:func:`piezostage.controllers.design.design_model`), plus the second mode for B1 when the
    model is a Stage (METHOD §5 tunes B1 on the plant including it).
    """

    params: StageParams
    """nominal parameters of the axis"""
    fs: float
    """sampling rate the knowledge refers to [Hz]"""
    delay_samples: int = 1
    """computation / IO delay in samples"""
    amp_bandwidth: float = 0.0
    """amplifier (or lumped analogue lag) first-order corner [Hz] (0 = not modelled)"""
    sensor_bandwidth: float = 0.0
    """sensor first-order corner [Hz] (0 = not modelled)"""
    mode2: tuple | None = None
    """second mode (f [Hz], zeta [-], kappa [-]) or None"""
    noise_rms: float = 0.0
    """sensor noise RMS [m]"""
    tau_loop: float = 0.0
    """loop lag of METHOD §3.8: delay + ZOH half sample + first-order lags [s]"""
    source: str = "params"
    """'params', 'stage' or 'identified'"""
    stage: object = None
    """the Stage itself when the design model is one (B3 then records its open-loop experiment on it)"""


def design_plant(model, *, fs: float, axis: str = "x") -> DesignPlant:
    """the design-time knowledge (:class:`DesignPlant`) of a StageParams, Stage or identified model.

    The lag interpretation is the AISMC design's (:func:`~piezostage.controllers.design.design_model`):
    a Stage's realism (delay, amplifier, sensor), an identified model's ``dead_time`` on top of the
    one-sample computation delay, or the METHOD default chain for a bare StageParams. Refuses a
    quasi-static identified model (``.dynamics == "quasi-static"``).
    """
    if isinstance(model, DesignPlant):
        return model
    if not isinstance(model, (StageParams, Stage)) and getattr(model, "dynamics", "full") == "quasi-static":
        raise DesignError("the identified model is quasi-static (no mass and damping identified, so no dynamics to "
                          "design against); identify a full-dynamics model (hfm with dynamics 'full')")
    fs = _fs(fs)
    dm = design_model(model, fs, axis)
    r = dm.stage.realism
    mode2 = None
    stage = None
    if isinstance(model, Stage):
        stage = model
        mr = model.realism
        mode2 = (mr.mode2_freq, mr.mode2_zeta, mr.mode2_kappa) if mr.mode2_kappa > 0 else None
    return DesignPlant(params=dm.params, fs=fs, delay_samples=r.delay_samples, amp_bandwidth=r.amp_bandwidth,
                       sensor_bandwidth=r.sensor_bandwidth, mode2=mode2, noise_rms=dm.noise_rms,
                       tau_loop=dm.tau_loop, source=dm.source, stage=stage)


def _fs(fs) -> float:
    return real("fs", fs, low=1e3, high=1e5)


# ------------------------------------------------------------------------------------------------
# B1: the linearised sampled loop and the PID search
# ------------------------------------------------------------------------------------------------
def _stiffnesses(p: StageParams) -> tuple[float, ...]:
    b = p.beta0 * p.sigma0
    return (p.k, p.k + b, p.k + 2 * b) if b > 0 else (p.k,)


def plant_discrete(dp: DesignPlant, fs: float, stiffness: float):
    """the linearised sampled plant DAC voltage -> sampled measurement as a discrete python-control
    system (amplifier, mechanics + second mode, sensor; ZOH exact, whole-sample delay exact)"""
    import control as ct

    p = dp.params
    Ts = 1.0 / fs
    mech = ct.tf([p.g_u], [p.m, p.c, stiffness])
    if dp.mode2 is not None:
        f2, z2, k2 = dp.mode2
        w2 = 2 * math.pi * f2
        mech = mech + ct.tf([k2 / p.k * p.g_u * w2 * w2], [1.0, 2 * z2 * w2, w2 * w2])
    G = ct.ss(mech)
    if dp.amp_bandwidth > 0:
        G = G * ct.ss(ct.tf([1.0], [1.0 / (2 * math.pi * dp.amp_bandwidth), 1.0]))
    if dp.sensor_bandwidth > 0:
        G = ct.ss(ct.tf([1.0], [1.0 / (2 * math.pi * dp.sensor_bandwidth), 1.0])) * G
    n = dp.delay_samples
    Gd = ct.c2d(G, Ts, "zoh")
    if n > 0:
        Gd = Gd * ct.ss(ct.tf([1.0], [1.0] + [0.0] * n, Ts))
    return Gd


def pid_discrete(gains: PIDGains):
    """the PID kernel's feedback path as a discrete python-control transfer function: e -> u, with
    the notch on the measurement in series when ``gains`` has one (the loop sees C N)"""
    import control as ct

    Ts = 1.0 / gains.fs
    wf = 2 * math.pi * gains.derivative_cutoff
    integ = ct.tf([Ts, 0.0], [1.0, -1.0], Ts)                       # I_k = I_{k-1} + Ts e_k
    der = ct.tf([wf, -wf], [1.0 + wf * Ts, -1.0], Ts)               # D_k = (D_{k-1} + wf (e_k - e_{k-1}))/(1 + wf Ts)
    C = gains.kp + gains.ki * integ + gains.kd * der
    nc = _notch_of(gains)
    if nc is not None:
        b0, b1, b2, a1, a2 = nc
        C = C * ct.tf([b0, b1, b2], [1.0, a1, a2], Ts)
    return C


def _notch_response(z, coefficients) -> np.ndarray:
    b0, b1, b2, a1, a2 = coefficients
    zi = 1.0 / z
    return (b0 + b1 * zi + b2 * zi * zi) / (1.0 + a1 * zi + a2 * zi * zi)


class _LoopGrid:
    """frequency responses of the sampled plant at the design stiffnesses, on one grid"""

    def __init__(self, dp: DesignPlant, fs: float, n: int = 6000):
        self.fs = fs
        Ts = 1.0 / fs
        w = np.geomspace(2 * math.pi * 0.05, math.pi * fs * 0.999, n)
        # refine around the resonances
        extra = []
        for kk in _stiffnesses(dp.params):
            w1 = math.sqrt(kk / dp.params.m)
            extra.append(np.linspace(0.8 * w1, 1.2 * w1, 400))
        if dp.mode2 is not None:
            w2 = 2 * math.pi * dp.mode2[0]
            extra.append(np.linspace(0.9 * w2, 1.1 * w2, 400))
        w = np.unique(np.concatenate([w] + [e[e < math.pi * fs * 0.999] for e in extra]))
        self.w = w
        self.z = np.exp(1j * w * Ts)
        self.P = []
        for kk in _stiffnesses(dp.params):
            self.P.append(_frequency_response(plant_discrete(dp, fs, kk), self.z))

    def controller(self, kp, ki, kd, wf, notch=None):
        """C(z) N(z) on the grid; ``notch`` the notch's biquad coefficients or None"""
        Ts = 1.0 / self.fs
        z = self.z
        integ = Ts * z / (z - 1.0)
        der = wf * (z - 1.0) / ((1.0 + wf * Ts) * z - 1.0)
        C = kp + ki * integ + kd * der
        return C if notch is None else C * _notch_response(z, notch)

    def metrics(self, kp, ki, kd, wf, notch=None):
        """worst (gm_db, pm_deg, ms) over the stiffnesses, and the crossover [Hz] per stiffness"""
        C = self.controller(kp, ki, kd, wf, notch)
        gm, pm, ms, wc = math.inf, 180.0, 0.0, []
        for P in self.P:
            L = C * P
            g, p_, m_, c = _grid_margins(self.w, L)
            gm, pm, ms = min(gm, g), min(pm, p_), max(ms, m_)
            wc.append(c)
        return gm, pm, ms, wc


def _frequency_response(G, z):
    """the SISO state-space system ``G``'s response C (zI - A)^-1 B + D at the points ``z``, one LU solve per
    point as python-control's own evaluation without slycot (``StateSpace.horner``), stacked into one call: the
    same LAPACK operations per point, so the same numbers bit for bit, without a Python loop over the points.
    A point on a pole (a singular solve) falls back to python-control's evaluation, which reports it."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (G.A, G.B, G.C, G.D))
    if A.shape[0] < 2:  # python-control's closed forms for 0 and 1 states
        return np.asarray(G(z)).reshape(-1)
    try:
        x = np.linalg.solve(z[:, None, None] * np.eye(A.shape[0]) - A, np.broadcast_to(B, (len(z),) + B.shape))
    except np.linalg.LinAlgError:
        return np.asarray(G(z)).reshape(-1)
    return (C @ x + D)[:, 0, 0]


def _grid_margins(w, L):
    mag = np.abs(L)
    ph = np.unwrap(np.angle(L))
    branch = np.floor((ph + math.pi) / (2 * math.pi))
    idx = np.flatnonzero(np.diff(branch) != 0)
    gm = math.inf
    for i in idx:
        # linear interpolation of |L| at the -180 deg crossing
        t = ((branch[i + 1]) * 2 * math.pi - math.pi - ph[i]) / (ph[i + 1] - ph[i]) if ph[i + 1] != ph[i] else 0.0
        mg = mag[i] + min(max(t, 0.0), 1.0) * (mag[i + 1] - mag[i])
        gm = min(gm, -20 * math.log10(max(mg, 1e-300)))
    cross = np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0)
    pm = 180.0
    wc = 0.0
    for i in cross:
        pm = min(pm, 180.0 - abs(math.degrees(float(np.angle(L[i])))))
        wc = max(wc, w[i])
    ms = float(np.max(1.0 / np.abs(1.0 + L)))
    return gm, pm, ms, wc / (2 * math.pi)


def _closed_loop_stable(dp: DesignPlant, gains: PIDGains) -> bool:
    import control as ct

    C = pid_discrete(gains)
    for kk in _stiffnesses(dp.params):
        L = ct.ss(C) * plant_discrete(dp, gains.fs, kk)
        cl = ct.feedback(L, 1)
        if np.max(np.abs(cl.poles())) >= 1.0 - 1e-9:
            return False
    return True


def pid_margins(gains: PIDGains, model, *, axis: str = "x") -> list[dict]:
    """Margins of the B1 loop per design stiffness (python-control ``stability_margins`` on the exact
    discrete loop, M_s on a dense grid): list of dicts with stiffness [N/m], gm_db, pm_deg, ms,
    crossover_hz, stable."""
    import control as ct

    dp = design_plant(model, fs=gains.fs, axis=axis)
    grid = _LoopGrid(dp, gains.fs)
    C = pid_discrete(gains)
    out = []
    for kk, P in zip(_stiffnesses(dp.params), grid.P):
        L = ct.ss(C) * plant_discrete(dp, gains.fs, kk)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, pm, _, _, wgc, _ = ct.stability_margins(L)
        Lw = grid.controller(gains.kp, gains.ki, gains.kd, 2 * math.pi * gains.derivative_cutoff, _notch_of(gains)) * P
        stable = bool(np.max(np.abs(ct.feedback(L, 1).poles())) < 1.0)
        out.append({"stiffness": kk, "gm_db": 20 * math.log10(gm) if gm and math.isfinite(gm) and gm > 0 else math.inf,
                    "pm_deg": float(pm), "ms": float(np.max(1.0 / np.abs(1.0 + Lw))),
                    "crossover_hz": float(wgc) / (2 * math.pi) if math.isfinite(wgc) else float("nan"),
                    "stable": stable})
    return out


def _notch_of(gains: PIDGains):
    if gains.notch_freq <= 0:
        return None
    return notch_coefficients(gains.notch_freq, gains.notch_zeta, 0.5 / gains.notch_q, gains.fs)


def design_pid(model, *, fs: float = 20000.0, crossover: float | None = None, kp: float | None = 0.0,
               kd: float | None = None, derivative_cutoff: float = 3000.0, gain_margin: float = 6.0,
               phase_margin: float = 45.0, max_sensitivity: float = 2.0, feedforward: bool = True,
               notch: bool | float = True, notch_width: float = 1.0, axis: str = "x") -> PIDGains:
    """B1: PID + model feedforward (METHOD §5), tuned on the linearised sampled loop.

    The default is the strong B1, what commercial piezo controllers ship: the derivative gain
    searched together with K_I, and an ideal notch on the measurement at the design model's
    small-signal resonance, which removes the resonance that limits K_I (on the twin K_I rises
    7x and the multi-frequency error falls from 30 to 2.1 per mille). METHOD §5's B1 as written
    is ``kd=0.0, notch=False`` (K_P = K_D = 0, K_I maximised).

    Parameters
    ----------
    model : StageParams, Stage or identified model
        the design model (see the module docstring).
    fs : float
        sampling rate [Hz].
    crossover : float or None
        target gain crossover [Hz] at the small-signal stiffness k + beta0 sigma0; K_I is then set to
        reach it instead of being maximised. A target whose loop is unstable at any design stiffness
        raises :class:`DesignError`; one that only misses the margins is accepted.
    kp, kd : float or None
        fixed K_P [V/m] and K_D [V s/m]; None searches them together with K_I (default K_P = 0,
        K_D searched).
    derivative_cutoff : float
        corner of the first-order derivative filter [Hz].
    gain_margin, phase_margin, max_sensitivity : float
        constraints [dB], [deg], [-].
    feedforward : bool
        add u_ff = [m r'' + c r' + k r + Psi(r)]/g_u (nominal model, no hysteresis). An identified model's
        input-side play operators (``input_play``) are compensated on the whole output (feedback +
        feedforward) by their analytic inverse.
    notch : bool or float
        an ideal notch on the measurement (zeros on the unit circle, part of the searched loop):
        True at the design model's small-signal resonance sqrt((k + beta0 sigma0)/m)/(2 pi), a
        number at that frequency [Hz] (default True); False none.
    notch_width : float
        the notch's relative -3 dB width [-] (pole damping ``notch_width``/2); a wide notch (1)
        stays effective while the resonance moves with the hysteresis state and a model error.
    axis : str
        axis of a Stage model.

    Returns
    -------
    PIDGains
    """
    fs = _fs(fs)
    dp = design_plant(model, fs=fs, axis=axis)
    gm_min = real("gain_margin", gain_margin, nonnegative=True)
    pm_min = real("phase_margin", phase_margin, nonnegative=True, high=90.0)
    ms_max = real("max_sensitivity", max_sensitivity, low=1.0)
    fc = real("derivative_cutoff", derivative_cutoff, positive=True)
    wf = 2 * math.pi * fc
    grid = _LoopGrid(dp, fs)
    p = dp.params
    # an identified model's input-side plays: the PID output passes through their inverse (the loop designed
    # here is then the linear one it sees)
    plays = () if isinstance(model, (Stage, StageParams)) else tuple(getattr(model, "input_play", ()) or ())
    g0 = p.g_u / (p.k + p.beta0 * p.sigma0)   # small-signal static gain [m/V]
    notch_kw = {}
    if notch is not False and notch is not None:
        f_n = math.sqrt((p.k + p.beta0 * p.sigma0) / p.m) / (2 * math.pi) if notch is True \
            else real("notch", notch, positive=True)
        if f_n >= 0.5 * fs:
            raise DesignError(f"the notch at {f_n:.4g} Hz is above the Nyquist frequency {0.5 * fs:g} Hz")
        width = real("notch_width", notch_width, positive=True, high=4.0)
        notch_kw = {"notch_freq": f_n, "notch_q": 1.0 / width, "notch_zeta": 0.0}
    nc = notch_coefficients(notch_kw["notch_freq"], 0.0, 0.5 / notch_kw["notch_q"], fs) if notch_kw else None

    def feasible(kp_, ki_, kd_):
        gm, pm, ms, _ = grid.metrics(kp_, ki_, kd_, wf, nc)
        return gm >= gm_min and pm >= pm_min and ms <= ms_max

    def max_ki(kp_, kd_):
        lo = 1e-3 / g0          # crossover ~ 0.16 mHz: always feasible if anything is
        if not feasible(kp_, lo, kd_):
            return 0.0
        hi = lo * 2.0
        while feasible(kp_, hi, kd_) and hi < 1e6 / g0:
            lo, hi = hi, hi * 2.0
        for _ in range(40):
            mid = math.sqrt(lo * hi)
            if feasible(kp_, mid, kd_):
                lo = mid
            else:
                hi = mid
            if hi / lo < 1.001:
                break
        return lo

    kp_fixed = None if kp is None else real("kp", kp, nonnegative=True)
    kd_fixed = None if kd is None else real("kd", kd, nonnegative=True)
    kp_ref = 1.0 / (p.g_u / p.k)                            # DC loop gain 1 [V/m]
    kd_ref = 2.0 * math.sqrt(p.k * p.m) / p.g_u             # critical damping [V s/m]
    kps = [kp_fixed] if kp_fixed is not None else [0.0] + [f * kp_ref for f in (0.01, 0.03, 0.1)]
    kds = [kd_fixed] if kd_fixed is not None else [0.0] + [f * kd_ref for f in (0.005, 0.01, 0.02, 0.03, 0.04, 0.06)]

    if crossover is not None:
        f_c = real("crossover", crossover, positive=True, high=0.5 * fs)
        kp_, kd_ = (kp_fixed or 0.0), (kd_fixed or 0.0)
        i_mid = 1 if len(grid.P) > 1 else 0
        idx = int(np.argmin(np.abs(grid.w - 2 * math.pi * f_c)))
        zc = grid.z[idx]
        # |C(z_c) P(z_c)| = 1 for K_I (bisection on the magnitude, monotone in K_I for K_P, K_D >= 0)
        lo, hi = 0.0, 1e6 / g0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            Ts = 1.0 / fs
            C = kp_ + mid * Ts * zc / (zc - 1.0) + kd_ * wf * (zc - 1.0) / ((1.0 + wf * Ts) * zc - 1.0)
            if nc is not None:
                C = C * _notch_response(zc, nc)
            if abs(C * grid.P[i_mid][idx]) < 1.0:
                lo = mid
            else:
                hi = mid
        ki = 0.5 * (lo + hi)
        gains = PIDGains(fs=fs, kp=kp_, ki=ki, kd=kd_, derivative_cutoff=fc,
                         feedforward=p if feedforward else None, u_min=p.u_min, u_max=p.u_max, **notch_kw, input_play=plays)
        if not _closed_loop_stable(dp, gains):
            gm = grid.metrics(kp_, ki, kd_, wf)[0]
            raise DesignError(f"PID with crossover {f_c:g} Hz (K_I = {ki:.3g} V/(m s)) gives an unstable sampled loop "
                              f"(worst gain margin {gm:.2f} dB over the stiffness range); choose a lower crossover")
        return gains

    best = (0.0, 0.0, 0.0)
    for kp_ in kps:
        for kd_ in kds:
            ki_ = max_ki(kp_, kd_)
            if ki_ > best[1] * 1.001:
                best = (kp_, ki_, kd_)
    kp_, ki, kd_ = best
    if ki <= 0.0:
        raise DesignError(f"no K_I > 0 meets gain margin >= {gm_min:g} dB, phase margin >= {pm_min:g} deg and "
                          f"M_s <= {ms_max:g} on this plant at fs = {fs:g} Hz")
    gains = PIDGains(fs=fs, kp=kp_, ki=ki, kd=kd_, derivative_cutoff=fc, feedforward=p if feedforward else None,
                     u_min=p.u_min, u_max=p.u_max, **notch_kw, input_play=plays)
    for _ in range(20):   # the grid check missed a pole outside the unit circle: back off
        if _closed_loop_stable(dp, gains):
            return gains
        gains = PIDGains(fs=fs, kp=kp_, ki=gains.ki * 0.9, kd=kd_, derivative_cutoff=fc,
                         feedforward=p if feedforward else None, u_min=p.u_min, u_max=p.u_max, **notch_kw, input_play=plays)
    raise DesignError(f"the PID loop is unstable at fs = {fs:g} Hz for every K_I tried")


# ------------------------------------------------------------------------------------------------
# B2 / B3
# ------------------------------------------------------------------------------------------------
def smc_defaults(model, *, fs: float, bandwidth: float | None = None, axis: str = "x") -> dict:
    """the B2 rules at fs: surface bandwidth f_s [Hz], observer pole p_o [rad/s], K [m/s^2], a [1/s].

    f_s = 400 Hz (METHOD §5) rescaled by 145 us / tau_loop when the loop lag exceeds the paper's
    (METHOD §7.14, §3.8); p_o = max(p_o,ref T_s-scaled, 4 w_s) with p_o,ref = 2 pi 2000 rad/s at
    20 kHz, capped at 2 pi 2000; K = 1.2 beta0 sigma0/(sigma1 m); a = 0.1/T_s (phi = K T_s/0.1).
    """
    fs = _fs(fs)
    dp = design_plant(model, fs=fs, axis=axis)
    p = dp.params
    forced = bandwidth is not None
    if forced:
        f_s = real("bandwidth", bandwidth, positive=True)
    else:
        f_s = SURFACE_HZ * min(1.0, TAU_LOOP_REF / dp.tau_loop)
    w_s = 2 * math.pi * f_s
    p_o = max(min(2 * math.pi * OBSERVER_HZ, OBSERVER_POLE_TS * fs), 4.0 * w_s)
    if p_o / fs > 1.0:
        if forced:
            raise DesignError(f"bandwidth {f_s:g} Hz needs an observer pole p_o >= 4 w_s = {p_o:.4g} rad/s, which breaks "
                              f"p_o*T_s <= 1 at fs = {fs:g} Hz (p_o*T_s = {p_o / fs:.3g}, {p_o / fs - 1:.0%} too high); "
                              f"use a bandwidth <= {fs / 4 / (2 * math.pi):.4g} Hz")
        p_o = fs
    if p.sigma1 > 0 and p.beta0 > 0:
        K = 1.2 * p.beta0 * p.sigma0 / (p.sigma1 * p.m)
    else:
        raise DesignError("the model has no hysteresis (beta0 = 0 or sigma1 = 0): the SMC gain rule "
                          "K = 1.2 beta0 sigma0/(sigma1 m) gives no gain")
    return {"surface_hz": f_s, "observer_pole": p_o, "K": K, "layer_gain": 0.1 * fs, "plant": dp}


def design_smc(model, *, fs: float = 20000.0, bandwidth: float | None = None, sign: bool = False,
               gain_factor: float = 1.0, axis: str = "x") -> SMCGains:
    """B2: conventional SMC with fixed gain and PID-type surface (METHOD §5).

    lambda1 = sqrt(2) w_s, lambda0 = w_s^2 with w_s = 2 pi ``bandwidth`` (default 400 Hz, lowered when
    the loop lag is longer than the paper's, see :func:`smc_defaults`); K = ``gain_factor`` x
    1.2 beta0 sigma0/(sigma1 m) (320 m/s^2 on the twin); phi = K T_s/0.1 (a = K/phi = 0.1/T_s), or
    phi = 0 with ``sign=True`` (variant B2-sign). Observer pole as the AISMC's (p_o T_s <= 1).

    ``model``: the design model (see :func:`design_pid`); ``fs`` [Hz]; ``axis`` of a Stage model.
    """
    d = smc_defaults(model, fs=fs, bandwidth=bandwidth, axis=axis)
    fs = _fs(fs)
    p = d["plant"].params
    gf = real("gain_factor", gain_factor, positive=True)
    w_s = 2 * math.pi * d["surface_hz"]
    K = gf * d["K"]
    phi = 0.0 if bool(sign) else K / d["layer_gain"]
    return SMCGains(fs=fs, model=p, lambda1=math.sqrt(2.0) * w_s, lambda0=w_s * w_s, K=K, phi=phi,
                    observer_pole=d["observer_pole"], u_min=p.u_min, u_max=p.u_max)


def span_of(span) -> tuple[float, float]:
    """``span`` checked: (x_lo, x_hi) [m] with x_hi > x_lo"""
    try:
        lo, hi = (real("span", v) for v in span)
    except TypeError as exc:
        raise ParameterError(f"span must be (x_lo, x_hi) [m], got {span!r}") from exc
    if not hi > lo:
        raise ParameterError(f"span must be (x_lo, x_hi) with x_hi > x_lo [m], got {span!r}")
    return lo, hi


def design_smc_pi(model, *, fs: float = 20000.0, span=(10e-6, 40e-6), record=None, n_operators: int = 10,
                  bandwidth: float | None = None, gain_factor: float = 0.3, axis: str = "x") -> SMCPIGains:
    """B3: B2 with K = ``gain_factor`` x 320 m/s^2 (0.3 by default) and the direct inverse PI operator fitted
    to an open-loop ``record = (u [V], y [m], dt [s])``.

    The inverse is identified by least squares of u on [w, F_{r_i}[w]] (+ offset) with
    w = (k x + Psi(x))/g_u built from the measured x of the 1 Hz open-loop record spanning the operating
    displacement interval ``span`` [m]; n operators with thresholds r_i = i dw/(2n). ``ps.design_smc_pi``
    (:func:`piezostage.tuning.baselines.design_smc_pi`) makes the record by simulation when none is given.

    ``fs`` [Hz]; ``n_operators``: play operators of the inverse; ``bandwidth`` [Hz] of the surface
    (as B2); ``axis`` of a Stage model.
    """
    from ..models.hysteresis.prandtl_ishlinskii import fit_direct_inverse

    fs = _fs(fs)
    dp = design_plant(model, fs=fs, axis=axis)
    lo, hi = span_of(span)
    n = integer("n_operators", n_operators, low=1, high=100)
    smc = design_smc(dp, fs=fs, bandwidth=bandwidth, gain_factor=gain_factor)
    if record is None:
        raise ParameterError("record must be the open-loop record (u [V], y [m], dt [s]) the inverse PI operator is "
                             "fitted to; piezostage.design_smc_pi records one on the model when none is given")
    try:
        u, y, dt = record
    except (TypeError, ValueError) as exc:
        raise ParameterError("record must be a tuple (u [V], y [m], dt [s])") from exc
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    real("record dt", dt, positive=True)
    if u.shape != y.shape or u.size < 10 * (n + 2):
        raise ParameterError(f"record u and y must be 1-D of one length >= {10 * (n + 2)}, got {u.shape} and {y.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ParameterError("record u and y must be finite")
    p = dp.params
    w = (p.k * y + p.Psi(y)) / p.g_u
    inv, offset = fit_direct_inverse(w, u, n_operators=n)
    pp = inv.params
    return SMCPIGains(smc=smc, pi_p0=pp.p0, pi_weights=pp.weights, pi_thresholds=pp.thresholds,
                      pi_offset=offset, span=(lo, hi))
