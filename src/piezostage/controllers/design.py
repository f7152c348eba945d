"""Design of the AISMC from a nominal or identified model (METHOD §3.8), with simulation-based
choice of the bandwidth.

``design_aismc(model, fs=...)`` first applies the §3.8 rules at the sampling rate fs
(T_s = 1/fs):

* a = min(0.25/T_s, 0.72/tau_loop) (boundary-layer gain, a T_s in [0.1, 0.3]; the second bound
  keeps the 20 kHz default's phase margin when analogue lags dominate the loop lag); rho = 0.5;
* f_n: w_n tau_loop <= 0.35 with tau_loop the loop lag (computation delay + ZOH + the model's I/O
  lag), and f_n <= 0.5 f_1 (f_1 = sqrt(k/m)/2 pi); zeta = 1/sqrt(2);
* p_o = max(4 w_n, min(2 pi 2 kHz, 0.63/T_s)), capped at p_o T_s <= 1 (the robust variant in LQR mode:
  1.45 x that, capped at p_o T_s <= 0.95);
* l0 = rho_l m a^2 / (4 beta0) with rho_l = 0.5 (dual-observer rule 1); l1 = 2e3 s/m (a/5000)^2;
* mu >= 3 sigma_s a / rho (drift rule; sigma_s = RMS of the velocity-estimate noise of the HGO for
  the model's sensor noise and ADC step), K0 = max(50, mu), K_max = 2000 m/s^2 scaled with the
  input authority (u_max - u_min) g_u / m, gamma = a / (25 ms);
* fixed-time mode: T_f = 2 ms, tau_min = max(0.5 ms, 10 T_s) (k2(tau_min) T_s <= 0.4), Q from a
  150 Hz design;
* lag compensation tau_p = 0.7 tau_loop: the stiffness and hysteresis terms of Eq. (7) are evaluated
  at the state predicted over 70 % of the loop lag (see below); transient layer tau_v = tau_loop +
  2/p_o (the loop lag plus the HGO's velocity lag): the robust part saturates at
  K_hat + a tau_v |v0|.

Why the lag compensation (not in METHOD §3.2). Eq. (7) cancels the stiffness k x (k/m = 3.7e7 s^-2,
the 1 kHz resonance) with the measurement y_k, but the voltage computed at t_k acts tau_loop later
(1.5 samples + amplifier + sensor, 145 us at 20 kHz). The residual k (x(t) - x(t - tau_loop)) ~
k tau_loop x' is a matched perturbation proportional to the velocity (about 5000 1/s x x', plus the
same effect through the hysteresis stiffness beta0 (sigma0 - sigma1 sgn(x') z) cancelled by z0_hat)
that the s-loop must reject; in closed loop it is feedback, and it leaves a lightly damped pair near
250 Hz (zeta ~ 0.2, decay ~ 300 1/s on the twin) that dominated the METHOD §6.1 transient
(settling 14 ms). Evaluating the cancellation at y + tau_p x2_hat (and z0_hat + tau_p dz0/dt)
removes most of it. The prediction is a lead (x2_hat itself lags), so it over-compensates at high
frequency: on the sampled twin loop linearised at the mean hysteresis slope (dz/dx = sigma0) the
slowest closed-loop decay rate is best for tau_p = 0.7-0.85 tau_loop (750-1200 1/s for f_n =
330-500 Hz, against 300 1/s without compensation) and the loop loses stability when tau_p exceeds
1.2-1.4 tau_loop; 0.7
keeps a margin of about 1.7x against an over-estimated lag (an under-estimated one only gives back
part of the ringing).

Why the transient layer (METHOD §3.5 ties phi = K_hat / a). At the start of a run the nominal
control jumps to v0(0) = -K_n eps(0) (126 m/s^2 for the 20 um error of the §6.1 transient at
400 Hz), but its effect reaches the measured velocity only tau_v later, so s = e2 - e2(0) - I
picks up about -tau_v v0 (0.04 m/s against phi = 0.01 m/s): the robust part saturates at K_hat
and the loop runs bang-bang with a large overshoot. Raising the saturation level by a tau_v |v0|
keeps the s-loop linear (gain a) through the transient; in steady tracking |v0| is a few m/s^2 and
the layer is the METHOD's.

With ``auto=True`` (default) and no forced ``bandwidth``, the design is then chosen by simulating
the sampled loop with the compiled simulator on a *design stage*: the nominal model with the
model's loop lag, sensor noise, quantisation and input saturation, tracking a 0.25 s
multi-frequency reference. For each boundary-layer gain a in {1, 0.75, 0.55} x the rule and each
rho_l in {0.5, 0.75, 1} (unless forced), a grid and a bisection find the largest bandwidth f_crit
whose loop is stable (no divergence, no saturation, K_hat below K_max, no jump of the error); the
candidate is f_n = f_crit / 1.3, i.e. the loop stays stable at 1.3 x its bandwidth. Among the
candidates the one with the best rejection of a matched disturbance at 20 Hz by the analytic
estimate (E1)/(E2) of METHOD §3.7 (|e1/Delta| ~ w^2 / (c_z k1)) is kept. The observer pole follows
p_o >= 4 w_n; the as-written variant does not push it higher, because the lightly damped modes above
the first resonance that limit it are not in the model. The robust variant does (ROBUST_PO_FACTOR):
measured on the twin with its second mode, the faster velocity estimate lowers the worst draw of the
default uncertainty set (benchmarks/RESULTS.md); on a stage with strong unmodelled modes near 3 kHz
the as-written pole is the safer choice. If no candidate passes, the rules fall back to a smaller a, a
softer observer correction and lower bandwidths. :class:`~piezostage.errors.DesignError` is raised,
naming the rule and by how much, when forced options break p_o T_s <= 1 or a T_s <= 0.3 or give an
unstable sampled loop, and when no bandwidth at all gives a stable loop on the design model (the
sampling rate too low for the model's resonance: on the twin below 6 kHz). Between 6 and 8 kHz a
design can pass the design model and still fail on the full twin (the unmodelled 4.2 kHz mode
aliases, the true plant differs): measured on the twin's multi-frequency reference, 1259 / 117 /
3.7 / 2.7 / 1.4 per mille at 6 / 7 / 7.5 / 8 / 10 kHz. Check a low-rate design with
:func:`~piezostage.simulation.simulate` or :func:`~piezostage.scale.monte_carlo` first.

Why ``purpose="learning"``. With a learned feedforward (:mod:`piezostage.learning`) doing the
tracking, what is left on the true displacement is the sensor noise n the feedback feeds back,
x = -T(z) n (T the complementary sensitivity): the feedback should pass little noise, not track
tightly, and the learning removes the repeated error a softer loop leaves. The tracking design's
linearised T peaks at about 2.6 near 300-400 Hz on the twin (the LQR pair at zeta = 1/sqrt(2) inside
the s-loop of gain a, with the dual observer's correction and the lag prediction); the learning
design keeps the tracking design's bandwidth f_n, boundary-layer gain a and HGO pole and damps that
peak: zeta = 0.85 (k2 = 1.7 w_n), rho_l = 0.35 (a softer dual-observer correction: the search picks
the largest rho_l, 1, for the 20 Hz disturbance rejection) and the lag prediction tau_p = 0.85 tau_loop
(the upper end of the best-decay range above); it is then checked on the design stage as a forced
design. Measured on the full twin at 20 kHz, multi (benchmarks/RESULTS.md, "Learning feedforward"):
the part of the true error that changes with the noise draw falls from 0.038 to 0.031 per mille,
and with learning the error after 10 trials from 0.039 to 0.032. Without learning the loop tracks a
little less tightly and is still robust (bench_robustness: stiffness x0.7 / x1.3 1.4 / 1.5 against
0.77 / 1.04 per mille, no trip; the default set's 256 draws: worst 1.98 against 1.63, median 0.98
against 0.65, no trip). Chosen on those measurements: zeta = 1 passes less noise still (0.029) but trips on plants whose mass and stiffness
are both low (m x0.72, k x0.77: the stiffness over-cancellation and the larger k2 together); a
lower bandwidth passes *more* noise on this loop (zeta = 1, rho_l = 1: f_n = 200 / 276 / 350 /
425 Hz gave 0.045 / 0.037 / 0.033 / 0.034), and an HGO pole of 2-2.4 kHz instead of 2.9 lost the
stiffness x0.7 case (2.8-5.3 per mille or a trip): the peak, not the bandwidth, carries the noise.

What the design knows about the I/O chain:
* a :class:`~piezostage.models.twin.Stage`: ``stage.nominal_params(axis)``, and from
  ``stage.realism`` the delay, amplifier and sensor lags, noise and quantisation (not the
  mismatch, second mode, coupling or creep, which stay unknown);
* an identified model (``.params``, ``.dead_time`` [s], ``.noise_rms`` [m]): ``dead_time`` is the
  lag between the held DAC voltage and the sampled measurement (the analogue chain); the
  controller's one-sample computation delay is added to it (if an identifier includes that delay
  in ``dead_time`` the design is one sample conservative); its input-side play operators
  (``.input_play``) go into the design stage and into the gains (the controller inverts them); a model
  whose provenance says its resonance is not determined by the record
  (``provenance["resonance"]["determined"]`` False) is designed at the lowest resonance the record
  allows (``provenance["resonance"]["f1_bound_hz"]``: the moving mass raised to k / w_bound^2, with a
  warning), and refused when that bound is not recorded;
* a bare :class:`~piezostage.models.params.StageParams`: nothing; the METHOD §6.3/§6.5 default
  chain is assumed (one-sample delay, 3 kHz amplifier, 10 kHz sensor, 2 nm RMS noise, 16-bit I/O).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .._validation import choice, integer, real
from ..errors import DesignError, IdentificationWarning, ParameterError, SimulationError
from ..models.params import StageParams
from ..models.twin import AXES, Realism, Stage
from ..observers.hgo import hgo_noise_rms
from .aismc import ADAPTIVE_LAWS, AISMC, HGO_METHODS, PURPOSES, SWITCHING, VELOCITY_OBSERVERS, AISMCGains, check_mode

__all__ = ["design_aismc", "DesignModel", "design_model", "loop_check", "error_gain", "rejection_objective",
           "FS_DESIGN_RANGE", "PURPOSES"]

FS_DESIGN_RANGE = (1e3, 1e5)
#: boundary-layer gain a T_s of the rules, and the limits a user may force
A_TS_RULE = 0.25
A_TS_MAX = 0.3
#: ... and a tau_loop <= 0.72 (the 20 kHz default a = 5000 1/s with its 145 us loop lag), so that the
#: s-loop keeps its phase margin when analogue lags, not the sample period, dominate (e.g. at 50 kHz)
A_TAU = 0.72
#: HGO rule p_o T_s <= 1; the default p_o of METHOD §2.1 and its T_s cap
PO_TS_MAX = 1.0
PO_DEFAULT = 2 * math.pi * 2000.0
PO_TS_DEFAULT_CAP = 0.63
#: f_n rule: w_n tau_loop <= 0.35, f_n <= 0.5 f_1
WN_TAU = 0.35
#: lag compensation: prediction horizon of the model cancellation as a fraction of the loop lag
LAG_FRACTION = 0.7
#: bandwidth margin of the auto-design: the chosen f_n must also be stable at this multiple
MARGIN = 1.3
#: design variants: "robust" (default) adds the online stiffness estimate and a wider bandwidth
#: margin to the auto-design; "as-written" is METHOD §3.8 as written: the rule design (bandwidth
#: w_n tau_loop = 0.35, a T_s = 0.25, rho_l = 0.5, ...), no stiffness estimate, no lag terms
#: (tau_p = tau_v = 0: Eq. (7) and §3.5 literally), no simulation search
VARIANTS = ("robust", "as-written")
#: robust variant: bandwidth margin (f_n = f_crit / ROBUST_MARGIN) and stiffness-estimate rate [1/s]
ROBUST_MARGIN = 1.65
ROBUST_K_ADAPT = 5.0
#: robust variant: running-mean window of the stiffness estimate [Hz] (a 1 Hz window let the estimate
#: ripple with the reference and ring with the loop near f_n on plants whose stiffness and force per
#: volt are both off; chosen by the scenario search of piezostage.tuning on the default set)
ROBUST_K_WINDOW_HZ = 0.15
#: robust variant: the HGO double pole p_o is this multiple of the as-written rule's (at 20 kHz 2 kHz ->
#: 2.9 kHz, p_o T_s 0.63 -> 0.91): the faster velocity estimate keeps the s-loop's phase on plants
#: whose effective mass is low (low m, high T, low k: the worst draws of the default set). Chosen on the
#: design stage's scenario set (32 draws of seed 1): x1.0 / 1.3 / 1.45 gave a worst RMS of 3.9 / 1.7 / 1.4
#: per mille there (benchmarks/RESULTS.md, the bench's 256 draws of seed 0 checked afterwards). LQR mode
#: only: from rest the faster HGO peaks more, which delays the fixed-time mode's finite-time transient
#: (ideal plant: settled 2.55 ms instead of within T_f + 0.5 ms; twin 3.15 instead of 3.05 ms)
ROBUST_PO_FACTOR = 1.45
#: purpose="learning": the LQR damping, the dual-observer parameter rho_l and the lag prediction (a
#: fraction of the loop lag) that shape the tracking design's loop for noise (module docstring)
LEARNING_ZETA = 0.85
LEARNING_RHO_L = 0.35
LEARNING_LAG_FRACTION = 0.85
#: a model whose resonance its record does not determine (only a lower bound f_b) is designed with the
#: resonance assumed in [f_b, RESONANCE_SPREAD f_b]: the model at the geometric middle, the auto-design's loop
#: stable at both ends (Eq. (7)'s loop gains m (v0 + v1) change with the mass, so by the square of the factor)
RESONANCE_SPREAD = 2.0
_AUTO_FACTORS = (0.5, 0.7, 1.0, 1.3, 1.7, 2.2)
_BISECT = 3
_JUMP = 2.0
#: boundary-layer gains tried, relative to the rule
_A_FACTORS = (1.0, 0.75, 0.55)
#: dual-observer damping parameters rho_l tried (rule 1, rho_l in (0, 1])
_RHO_L = (0.5, 0.75, 1.0)
#: frequency at which the disturbance rejection (E1)/(E2) is compared [Hz]
_F_OBJECTIVE = 20.0
_DESIGN_DURATION = 0.25
_WINDOW_START = 0.1


@dataclass(frozen=True)
class DesignModel:
    """What the design knows: nominal parameters, loop lag and the design stage built from them."""

    params: StageParams
    """nominal parameters of the axis"""
    tau_loop: float
    """loop lag at fs: computation delay + ZOH + I/O lags [s]"""
    noise_rms: float
    """sensor noise RMS per sample [m]"""
    adc_lsb: float
    """ADC step [m] (0 = none)"""
    stage: Stage
    """the design stage simulated by the auto-design"""
    source: str
    """"stage", "identified" or "params\""""
    check_stages: tuple = ()
    """the stages the auto-design checks instead of ``stage`` (a model whose resonance its record does not
    determine: the resonance at the two ends of its assumed range, f_b and RESONANCE_SPREAD x f_b, where
    the loop must be stable; empty otherwise)"""


def _realism_from_lag(lag: float, fs: float, noise: float, base: Realism) -> Realism:
    """design realism: one-sample computation delay, plus the analogue lag ``lag`` as whole
    samples of delay and a first-order lag for the remainder"""
    extra = int(math.floor(lag * fs + 1e-9))
    delay = min(7, 1 + extra)
    rest = max(0.0, lag - (delay - 1) / fs)
    amp = 1.0 / (2 * math.pi * rest) if rest > 1e-9 else 0.0
    return Realism.ideal().replace(noise_rms=noise, adc_bits=base.adc_bits, adc_range=base.adc_range,
                                   dac_bits=base.dac_bits, dac_range=base.dac_range, delay_samples=delay,
                                   amp_bandwidth=amp)


def _resonance_at_bound(p: StageParams, res: dict) -> StageParams:
    """the design model of an identified model whose first resonance its record does not determine
    (``res`` = its provenance["resonance"]): the static map as identified (k, g_u, c kept), the
    resonance assumed between the lowest value the record allows, f_b = ``res["f1_bound_hz"]``, and
    RESONANCE_SPREAD x f_b, the model at their geometric middle (the mass m = k / w^2; the auto-design
    checks both ends, see :class:`DesignModel`), stated as an :class:`IdentificationWarning`. Without a
    bound (a model saved before it was recorded) the model is refused."""
    bound = res.get("f1_bound_hz")
    f1 = math.sqrt(p.k / p.m) / (2 * math.pi)
    if bound is None or not math.isfinite(bound) or not bound > 0:
        raise DesignError(f"the identified model's dynamics are not determined by its record: "
                          f"{res.get('statement', 'see the model provenance')}")
    f_d = min(f1, bound * math.sqrt(RESONANCE_SPREAD))
    warnings.warn(f"the identified model's first resonance {f1:.4g} Hz is not determined by its record (it is at "
                  f"least {bound:.4g} Hz); the design assumes it between {bound:.4g} and {RESONANCE_SPREAD * bound:.4g} Hz: "
                  f"the model at {f_d:.4g} Hz (moving mass {p.k / (2 * math.pi * f_d) ** 2:.4g} kg instead of "
                  f"{p.m:.4g} kg), the loop checked at both ends", IdentificationWarning, stacklevel=4)
    return p.replace(m=p.k / (2 * math.pi * f_d) ** 2)


def design_model(model, fs: float, axis: str = "x") -> DesignModel:
    """interpret ``model`` (StageParams, Stage or identified model) for a design at ``fs`` [Hz]"""
    if isinstance(model, Stage):
        choice("axis", axis, AXES)
        p = model.nominal_params(axis)
        r = model.realism
        rd = Realism.ideal().replace(noise_rms=r.noise_rms, adc_bits=r.adc_bits, adc_range=r.adc_range,
                                     dac_bits=r.dac_bits, dac_range=r.dac_range, delay_samples=r.delay_samples,
                                     amp_bandwidth=r.amp_bandwidth, sensor_bandwidth=r.sensor_bandwidth,
                                     slew_rate=r.slew_rate)
        tau = r.io_lag_s(fs)
        src = "stage"
    elif isinstance(model, StageParams):
        p = model
        d = Realism()
        rd = Realism.ideal().replace(noise_rms=d.noise_rms, adc_bits=d.adc_bits, adc_range=d.adc_range,
                                     dac_bits=d.dac_bits, dac_range=d.dac_range, delay_samples=d.delay_samples,
                                     amp_bandwidth=d.amp_bandwidth, sensor_bandwidth=d.sensor_bandwidth)
        tau = rd.io_lag_s(fs)
        src = "params"
    elif isinstance(getattr(model, "params", None), StageParams):
        p = model.params
        lag = real("model.dead_time", getattr(model, "dead_time", 0.0), nonnegative=True)
        noise = real("model.noise_rms", getattr(model, "noise_rms", Realism().noise_rms), nonnegative=True)
        if lag > 7.0 / fs:
            raise DesignError(f"the model's dead time {lag * 1e6:.4g} us exceeds 7 samples at fs = {fs:g} Hz; "
                              "sample faster or identify the lag again")
        res = (getattr(model, "provenance", None) or {}).get("resonance") or {}
        if res.get("determined") is False:
            p = _resonance_at_bound(p, res)
        rd = _realism_from_lag(lag, fs, noise, Realism())
        plays = tuple(getattr(model, "input_play", ()) or ())
        if plays:  # input-side hysteresis: the design stage has it, the designed controller inverts it
            rd = rd.replace(input_play=plays)
        tau = lag + 1.5 / fs
        src = "identified"
    else:
        raise ParameterError("model must be a StageParams, a Stage or an identified model with .params (StageParams), "
                             f".dead_time [s] and .noise_rms [m]; got {type(model).__name__}")
    stage = Stage(x=p, y=p, z=p, realism=rd, name="aismc-design")
    ends = ()
    if src == "identified" and res.get("determined") is False:  # the resonance at the ends of its assumed range
        f_b = res["f1_bound_hz"]
        ends = tuple(Stage(x=q, y=q, z=q, realism=rd, name=f"aismc-design-{f:.0f}Hz") for f in
                     (f_b, RESONANCE_SPREAD * f_b) for q in (p.replace(m=p.k / (2 * math.pi * f) ** 2),))
    lsb = rd.adc_range / 2.0 ** rd.adc_bits if rd.adc_bits > 0 else 0.0
    return DesignModel(params=p, tau_loop=tau, noise_rms=rd.noise_rms, adc_lsb=lsb, stage=stage, source=src,
                       check_stages=ends)


def error_gain(gains: AISMCGains, f: float) -> float:
    """|e1/Delta| at f [Hz] of METHOD §3.7: (E2) with the dual-observer correction, (E1) with l0 = 0 [s^2]"""
    w = 2 * math.pi * f
    p = 1j * w
    k1, k2 = gains.lqr_gains
    nom = p * p + k2 * p + k1
    if gains.c_z > 0:
        return float(abs(p * p / ((p * p + gains.a * p + gains.c_z) * nom)))
    return float(abs(p / ((p + gains.a) * nom)))


def rejection_objective(gains: AISMCGains) -> float:
    """what the auto-design maximises among the designs that are stable with margin: the rejection
    1/|e1/Delta| of a matched disturbance at 20 Hz, the range of the METHOD references"""
    return 1.0 / error_gain(gains, _F_OBJECTIVE)


def _forced(name, value, **kw):
    return None if value is None else real(name, value, **kw)


def loop_check(gains: AISMCGains, stage: Stage, *, seed: int = 0, duration: float = _DESIGN_DURATION) -> dict:
    """simulate ``gains`` on ``stage`` tracking the multi-frequency reference; returns
    {"ok", "e_rms" [per mille], "growth", "saturated", "reason"} over the window after 0.1 s"""
    from ..signals.library import multi_reference
    from ..simulation.engine import simulate

    try:
        res = simulate(stage, controller=AISMC(gains), reference=multi_reference(), duration=duration, fs=gains.fs,
                       seed=seed)
    except SimulationError as exc:
        return {"ok": False, "e_rms": math.inf, "growth": math.inf, "saturated": 1.0, "reason": str(exc)}
    n0 = int(round(_WINDOW_START * gains.fs))
    e = res.x[n0:, 0] - res.r[n0:, 0]
    rng = float(np.ptp(res.r[n0:, 0]))
    h = e.size // 2
    e_rms = 1000 * float(np.sqrt(np.mean(e**2))) / rng
    first = float(np.sqrt(np.mean(e[:h] ** 2)))
    last = float(np.sqrt(np.mean(e[h:] ** 2)))
    growth = last / max(first, 1e-12)
    sat = float(np.mean(res.monitors["saturated"][n0:, 0] != 0))
    kmax_hit = float(np.max(res.monitors["K_hat"][n0:, 0])) >= 0.999 * gains.K_max
    reason = ""
    if not np.isfinite(e_rms):
        reason = "non-finite error"
    elif sat > 0.002:
        reason = f"the output saturated on {100 * sat:.2g} % of the samples"
    elif kmax_hit:
        reason = "the adaptive gain reached K_max"
    elif e_rms > 50.0:
        reason = f"the tracking error is {e_rms:.3g} per mille of range (limit cycle or instability)"
    return {"ok": not reason, "e_rms": e_rms, "growth": growth, "saturated": sat, "reason": reason}


def design_aismc(model, *, fs: float = 20000.0, mode: str = "lqr", bandwidth: float | None = None,
                 zeta: float | None = None, p_o: float | None = None, a: float | None = None,
                 rho: float | None = None, rho_l: float | None = None, l0: float | None = None,
                 l1: float | None = None, K0: float | None = None, mu: float | None = None,
                 K_max: float | None = None, gamma: float | None = None, mu_bar: float | None = None,
                 adaptive_law: str = "plestan", huang_dead_zone: bool = True, gamma_sigma: float = 0.0,
                 T_f: float | None = None, tau_min: float | None = None, fixed_time_bandwidth: float | None = None,
                 velocity_observer: str = "hgo", hgo_method: str = "euler", levant_L: float | None = None,
                 switching: str = "sat", preview_samples: float = 0.0, notch_freq: float | None = None,
                 z_bound: float | None = None, lag_compensation: float | None = None,
                 layer_lag: float | None = None, axis: str = "x", auto: bool = True,
                 seed: int = 0, variant: str = "robust", k_adapt: float | None = None,
                 purpose: str = "tracking") -> AISMCGains:
    """Design the AISMC for ``model`` at the sampling rate ``fs`` [Hz] (see the module docstring).

    ``model``: a :class:`StageParams` (nominal model), a :class:`Stage` (its nominal parameters of
    ``axis`` and its realism as design-time knowledge of lag and noise) or an identified model with
    ``.params``, ``.dead_time`` [s] and ``.noise_rms`` [m]. ``bandwidth`` is the LQR natural
    frequency f_n [Hz]; every other keyword is the :class:`AISMCGains` parameter of the same name
    (``rho_l`` sets l0 by rule 1, ``fixed_time_bandwidth`` is ``fixed_time_f_n``). ``None`` means
    "from the §3.8 rules". ``auto`` chooses the bandwidth, the boundary-layer gain a and rho_l by
    simulation (a few seconds, most of it the one-off compilation); ``auto=False`` returns the
    rule-based design without simulating. ``lag_compensation`` [s] and ``layer_lag`` [s]: None =
    0.7 tau_loop and tau_loop + 2/p_o (HGO; tau_loop for Levant), 0 = METHOD Eq. (7) / §3.5 as
    written. ``seed`` fixes the design-time noise.

    ``variant``: "robust" (default) switches on the online stiffness estimate (``k_adapt`` =
    5 1/s unless given, running-mean window 0.15 Hz), keeps the bandwidth at f_crit / 1.65 instead of f_crit / 1.3 (a
    doubled mass halves the loop gains; measured on the twin: mass x2 unstable at 506 Hz, 0.59 per
    mille at 400 Hz) and, in LQR mode, places the HGO pole 1.45 x higher (unless ``p_o`` is given);
    "as-written" is METHOD §3.8 as written: the rule design (``auto`` does not search), ``k_adapt`` = 0
    and ``lag_compensation`` = ``layer_lag`` = 0 (Eq. (7) and §3.5 literally) unless given. The gains
    record the variant (``AISMCGains.variant``).

    ``purpose``: "tracking" (default: the feedback tracks the reference) or "learning" (a learned
    feedforward tracks, :func:`piezostage.learning.learn`): the tracking design's bandwidth and
    boundary-layer gain with the loop shaped to pass less sensor noise, zeta = 0.85, rho_l = 0.35,
    tau_p = 0.85 tau_loop unless given (see the module docstring; robust variant only). The gains
    record it (``AISMCGains.purpose``).
    """
    purpose = choice("purpose", purpose, PURPOSES)
    if purpose == "learning":
        return _learning_design(model, {k: v for k, v in locals().items() if k not in ("model", "purpose")})
    variant = choice("variant", variant, VARIANTS)
    robust = variant == "robust"
    if not robust:
        lag_compensation = 0.0 if lag_compensation is None else lag_compensation
        layer_lag = 0.0 if layer_lag is None else layer_lag
    if k_adapt is None:
        k_adapt = ROBUST_K_ADAPT if robust else 0.0
    k_adapt = real("k_adapt", k_adapt, nonnegative=True)
    k_window = 2 * math.pi * (ROBUST_K_WINDOW_HZ if robust else 1.0)  # as-written: the field default (1 Hz), unused
    margin = ROBUST_MARGIN if robust else MARGIN
    fs = real("fs", fs, low=FS_DESIGN_RANGE[0], high=FS_DESIGN_RANGE[1])
    mode = check_mode(mode)
    adaptive_law = choice("adaptive_law", adaptive_law, ADAPTIVE_LAWS)
    velocity_observer = choice("velocity_observer", velocity_observer, VELOCITY_OBSERVERS)
    hgo_method = choice("hgo_method", hgo_method, HGO_METHODS)
    switching = choice("switching", switching, SWITCHING)
    seed = integer("seed", seed, low=0)
    if not isinstance(auto, bool):
        raise ParameterError(f"auto must be True or False, got {auto!r}")
    dm = design_model(model, fs, axis)
    P = dm.params
    # an identified model's input-side plays: the controller inverts them (the design stage has them)
    plays = dm.stage.realism.input_play if dm.source == "identified" else ()
    Ts = 1.0 / fs
    forced = {}

    # ---- forced values and the refusal rules ------------------------------------------------------
    f_forced = _forced("bandwidth", bandwidth, positive=True)
    po_forced = _forced("p_o", p_o, positive=True)
    a_forced = _forced("a", a, positive=True)
    if po_forced is not None:
        forced["p_o"] = po_forced
        if po_forced * Ts > PO_TS_MAX:
            raise DesignError(f"p_o*T_s = {po_forced * Ts:.3g} breaks the HGO rule p_o*T_s <= {PO_TS_MAX:g} (METHOD §2.1) "
                              f"by {100 * (po_forced * Ts / PO_TS_MAX - 1):.3g} %: p_o = {po_forced:.6g} rad/s at fs = {fs:g} Hz; "
                              f"use p_o <= {PO_TS_MAX * fs:.6g} rad/s")
    if a_forced is not None:
        forced["a"] = a_forced
        if a_forced * Ts > A_TS_MAX:
            raise DesignError(f"a*T_s = {a_forced * Ts:.3g} breaks the boundary-layer rule a*T_s <= {A_TS_MAX:g} (METHOD §3.5) "
                              f"by {100 * (a_forced * Ts / A_TS_MAX - 1):.3g} %: a = {a_forced:.6g} 1/s at fs = {fs:g} Hz; "
                              f"use a <= {A_TS_MAX * fs:.6g} 1/s")
    if f_forced is not None:
        forced["bandwidth"] = f_forced
    others = dict(zeta=zeta, rho=rho, rho_l=rho_l, l0=l0, l1=l1, K0=K0, mu=mu, K_max=K_max, gamma=gamma, mu_bar=mu_bar,
                  lag_compensation=lag_compensation, layer_lag=layer_lag)
    forced.update({k: v for k, v in others.items() if v is not None})

    # ---- the §3.8 rules ---------------------------------------------------------------------------
    a_rule = min(A_TS_RULE / Ts, A_TAU / dm.tau_loop)
    zeta_v = 1 / math.sqrt(2) if zeta is None else real("zeta", zeta)
    w1 = math.sqrt(P.k / P.m)
    wn_rule = min(WN_TAU / dm.tau_loop, 0.5 * w1)
    f_rule = wn_rule / (2 * math.pi)
    rho_v = 0.5 if rho is None else real("rho", rho, positive=True)
    rho_l_v = 0.5 if rho_l is None else real("rho_l", rho_l, positive=True, high=1.0)
    noise_eff = math.sqrt(dm.noise_rms**2 + dm.adc_lsb**2 / 12.0)
    auth = (P.u_max - P.u_min) * P.g_u / P.m
    twin_auth = 7.5 * 68.5 / 0.15

    def po_for(f_n, factor=ROBUST_PO_FACTOR if robust and mode == "lqr" else 1.0):
        if po_forced is not None:
            return po_forced
        base = max(4 * 2 * math.pi * f_n, min(PO_DEFAULT, PO_TS_DEFAULT_CAP / Ts))
        return min(base * factor, 0.95 * PO_TS_MAX / Ts)

    def gains_for(f_n, po, a_v, rho_l_here):
        sig_s = hgo_noise_rms(po, Ts, noise_eff) if velocity_observer == "hgo" else 0.0
        mu_v = max(5.0, 3 * sig_s * a_v / rho_v) if mu is None else real("mu", mu, positive=True)
        K0_v = max(50.0, mu_v) if K0 is None else real("K0", K0, positive=True)
        Kmax_v = max(2000.0 * auth / twin_auth, 4 * K0_v) if K_max is None else real("K_max", K_max, positive=True)
        gam_v = a_v / 0.025 if gamma is None else real("gamma", gamma, nonnegative=True)
        mub_v = 100.0 * mu_v if mu_bar is None else real("mu_bar", mu_bar, positive=True)
        if l0 is not None:
            l0_v = real("l0", l0, nonnegative=True)
        else:
            l0_v = rho_l_here * P.m * a_v**2 / (4 * P.beta0) if P.beta0 > 0 else 0.0
        l1_v = 2e3 * (a_v / 5000.0) ** 2 if l1 is None else real("l1", l1, nonnegative=True)
        tau_min_v = max(5e-4, 10 * Ts) if tau_min is None else real("tau_min", tau_min, positive=True)
        T_f_v = max(2e-3, tau_min_v + 1e-3) if T_f is None else real("T_f", T_f, positive=True)
        ftf = 150.0 if fixed_time_bandwidth is None else real("fixed_time_bandwidth", fixed_time_bandwidth, nonnegative=True)
        L_v = 10.0 if levant_L is None else real("levant_L", levant_L, positive=True)
        if lag_compensation is None:
            tp_v = LAG_FRACTION * dm.tau_loop
        else:
            tp_v = real("lag_compensation", lag_compensation, nonnegative=True)
        if layer_lag is None:
            tv_v = dm.tau_loop + (2.0 / po if velocity_observer == "hgo" else 0.0)
        else:
            tv_v = real("layer_lag", layer_lag, nonnegative=True)
        return AISMCGains(model=P, fs=fs, mode=mode, f_n=f_n, zeta=zeta_v, T_f=T_f_v, tau_min=tau_min_v,
                          fixed_time_f_n=ftf, velocity_observer=velocity_observer, hgo_method=hgo_method, p_o=po,
                          levant_L=L_v, a=a_v, rho=rho_v, K0=K0_v, mu=mu_v, K_max=Kmax_v, gamma=gam_v, mu_bar=mub_v,
                          adaptive_law=adaptive_law, huang_dead_zone=huang_dead_zone, gamma_sigma=gamma_sigma,
                          l0=l0_v, l1=l1_v, z_bound=z_bound, switching=switching, preview_samples=preview_samples,
                          notch_freq=0.0 if notch_freq is None else notch_freq, lag_compensation=tp_v,
                          layer_lag=tv_v, k_adapt=k_adapt, k_window=k_window, variant=variant, input_play=plays)

    a_v = a_rule if a_forced is None else a_forced
    f0 = f_rule if f_forced is None else f_forced
    rule_design = gains_for(f0, po_for(f0), a_v, rho_l_v)
    if not auto or not robust:
        return rule_design

    stage = dm.stage

    def check(g):
        # the auto-design and the stability checks run the fixed-time mode's steady law (LQR):
        # the gain table only shapes the first T_f and is checked separately below
        worst = None
        for st in dm.check_stages or (stage,):  # an undetermined resonance: both ends of its assumed range
            r = loop_check(g.replace(mode="lqr"), st, seed=seed)
            if not r["ok"]:
                return r if st is stage else dict(r, reason=f"on {st.name}: {r['reason']}")
            worst = r if worst is None or r["e_rms"] > worst["e_rms"] else worst
        return worst

    if f_forced is not None:
        res = check(rule_design)
        if not res["ok"]:
            raise DesignError(f"the forced design (f_n = {f_forced:g} Hz{_describe_forced(forced)}) gives an unstable "
                              f"sampled loop on the design model at fs = {fs:g} Hz: {res['reason']}")
        _check_fixed_time(rule_design, stage, seed, forced)
        return rule_design

    def search(a_here, rho_l_here, factors):
        """largest stable bandwidth f_crit on the design stage (grid, then bisection); the design is
        f_crit / MARGIN. Returns (objective, f_n, gains) or None if the lowest factor is unstable."""
        make = lambda f_n: gains_for(f_n, po_for(f_n), a_here, rho_l_here)  # noqa: E731
        results = {}
        ref = [math.inf]

        def run(f_n):
            if f_n not in results:
                r = check(make(f_n))
                # a jump of the error above twice the best seen marks the onset of a limit cycle
                if r["ok"] and r["e_rms"] > _JUMP * ref[0]:
                    r = dict(r, ok=False, reason=f"the error jumped to {r['e_rms']:.3g} per mille (from {ref[0]:.3g})")
                if r["ok"]:
                    ref[0] = min(ref[0], r["e_rms"])
                results[f_n] = r
            return results[f_n]

        lo = hi = None
        for fac in factors:
            if run(f_rule * fac)["ok"]:
                lo = f_rule * fac
            else:
                hi = f_rule * fac
                break
        if lo is None:
            return None
        if hi is not None:
            for _ in range(_BISECT):
                mid = math.sqrt(lo * hi)
                if run(mid)["ok"]:
                    lo = mid
                else:
                    hi = mid
        f_n = lo / margin
        # the design point itself: stable (the jump rule, relative to higher bandwidths, does not apply:
        # a lower bandwidth tracks less tightly by design)
        if not check(make(f_n))["ok"]:
            return None
        g = make(f_n)
        return rejection_objective(g), f_n, g

    best = None
    combos = [(fa, rl) for fa in ((1.0,) if a_forced is not None else _A_FACTORS)
              for rl in ((None,) if (l0 is not None or rho_l is not None) else _RHO_L)]
    for a_fac, rl in combos:
        cand = search(a_v * a_fac, rho_l_v if rl is None else rl, _AUTO_FACTORS)
        if cand is not None and (best is None or cand[0] > best[0]):
            best = cand
    if best is None and a_forced is None:
        best = search(0.4 * a_rule, rho_l_v, _AUTO_FACTORS[:4])
    if best is None and l0 is None and rho_l is None:
        best = search(0.4 * a_rule if a_forced is None else a_forced, 0.25, (0.25, 0.4, 0.55, 0.7))
    if best is None:
        if forced:
            raise DesignError(f"no stable sampled loop on the design model at fs = {fs:g} Hz with the forced options"
                              f"{_describe_forced(forced)} (bandwidths from {0.25 * f_rule:.4g} Hz tried)")
        # nothing passed on the design model: a design that saturates or diverges there is no design
        f1 = w1 / (2 * math.pi)
        raise DesignError(
            f"no stable AISMC design at fs = {fs:g} Hz for this model: every bandwidth from {0.25 * f_rule:.4g} Hz "
            f"saturated or diverged on the design model. The loop lag tau_loop = {dm.tau_loop * 1e6:.0f} us (1.5 samples "
            f"+ the model's I/O lag) is {w1 * dm.tau_loop:.2f} rad at the first resonance f1 = {f1:.4g} Hz, too much "
            f"for the model-based cancellation of the stiffness (on the twin the design works from about 8 kHz, "
            f"1.55 rad); use a higher sampling rate, or a baseline controller (pid, smc) at this rate")
    _, f_n, g_best = best
    _check_fixed_time(g_best, stage, seed, forced)
    return g_best


def _learning_design(model, kw: dict) -> AISMCGains:
    """``design_aismc(model, **kw, purpose="learning")`` (see the module docstring)"""
    if kw["variant"] != "robust":
        raise ParameterError(f"purpose='learning' shapes the robust design's loop; got variant={kw['variant']!r} "
                             "(as-written is METHOD §3.8 literally)")
    shaped = dict(kw)
    if kw["zeta"] is None:
        shaped["zeta"] = LEARNING_ZETA
    if kw["rho_l"] is None and kw["l0"] is None:
        shaped["rho_l"] = LEARNING_RHO_L
    if kw["lag_compensation"] is None:
        fs = real("fs", kw["fs"], low=FS_DESIGN_RANGE[0], high=FS_DESIGN_RANGE[1])
        shaped["lag_compensation"] = LEARNING_LAG_FRACTION * design_model(model, fs, kw["axis"]).tau_loop
    if kw["bandwidth"] is None and kw["auto"] is True:
        track = design_aismc(model, **kw)   # the tracking design: its bandwidth and boundary-layer gain
        shaped["bandwidth"] = track.f_n
        if kw["a"] is None:
            shaped["a"] = track.a
    try:
        g = design_aismc(model, **shaped)
    except DesignError as exc:
        raise DesignError(f"purpose='learning' (zeta {shaped['zeta']}, rho_l {shaped['rho_l']}, lag prediction "
                          f"{shaped['lag_compensation'] * 1e6:.4g} us): {exc}") from None
    return g.replace(purpose="learning")


def _describe_forced(forced: dict) -> str:
    return "" if not forced else " and " + ", ".join(f"{k}={v:g}" for k, v in forced.items())


def _check_fixed_time(g: AISMCGains, stage: Stage, seed: int, forced: dict) -> None:
    """the fixed-time mode must not destabilise the start of the run (checked on the design model)"""
    if g.mode != "fixed-time":
        return
    r = loop_check(g, stage, seed=seed)
    if not r["ok"]:
        raise DesignError(f"the fixed-time gain table (T_f = {g.T_f * 1e3:g} ms, tau_min = {g.tau_min * 1e3:g} ms) gives an "
                          f"unstable start on the design model at fs = {g.fs:g} Hz: {r['reason']}; increase tau_min or T_f")
