"""Rule-based design of the AISMC from a nominal or identified model (METHOD §3.8).

:func:`design_aismc_rules` applies the §3.8 rules at the sampling rate fs (T_s = 1/fs):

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

The rules give the *rule design*; the bandwidth, the boundary-layer gain a and rho_l chosen by
simulating the sampled loop (``auto=True`` of ``ps.design_aismc``) are design by simulation and live
above the simulator, in :mod:`piezostage.tuning.aismc`; :func:`aismc_rules` hands it what the rules
decided (:class:`AISMCRules`). :class:`~piezostage.errors.DesignError` is raised, naming the rule and
by how much, when forced options break p_o T_s <= 1 or a T_s <= 0.3.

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

import inspect
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

from .._validation import choice, real
from ..errors import DesignError, IdentificationWarning, ParameterError
from ..models.params import StageParams
from ..models.twin import AXES, Realism, Stage
from ..observers.hgo import hgo_noise_rms
from .aismc import ADAPTIVE_LAWS, HGO_METHODS, PURPOSES, SWITCHING, VELOCITY_OBSERVERS, AISMCGains, check_mode

__all__ = ["design_aismc_rules", "aismc_rules", "AISMCRules", "DesignModel", "design_model", "error_gain",
           "rejection_objective", "FS_DESIGN_RANGE", "PURPOSES"]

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
#: f_n rule: w_n tau_loop <= 0.35, f_n <= 0.5 f_1 (F1_FRACTION); the auto-design may go past the lag
#: bound (it simulates the lag), but not, for an identified model, past the resonance bound (it simulates
#: the model's own resonance, whose damping a record far below it does not pin down: tuning.aismc)
WN_TAU = 0.35
F1_FRACTION = 0.5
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
#: frequency at which the disturbance rejection (E1)/(E2) is compared [Hz]
_F_OBJECTIVE = 20.0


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

    @property
    def f_cap(self) -> float:
        """the highest bandwidth f_n [Hz] the auto-design may choose: F1_FRACTION x the first resonance for an
        identified model (the rules' resonance bound, see :mod:`piezostage.tuning.aismc`), none otherwise"""
        if self.source != "identified":
            return math.inf
        return F1_FRACTION * math.sqrt(self.params.k / self.params.m) / (2 * math.pi)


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


@dataclass(frozen=True)
class AISMCRules:
    """What the §3.8 rules decided for one design request (:func:`aismc_rules`): the rule design, and
    what a design by simulation (:mod:`piezostage.tuning.aismc`) may vary from it."""

    design: AISMCGains
    """the rule design"""
    model: DesignModel
    """the design model (its ``stage`` is the design stage a search simulates)"""
    f_rule: float
    """the rule bandwidth f_n [Hz] (w_n tau_loop <= 0.35, f_n <= 0.5 f_1)"""
    a_rule: float
    """the rule boundary-layer gain [1/s], min(0.25/T_s, 0.72/tau_loop)"""
    a: float
    """the boundary-layer gain of the design [1/s]: the rule's, or the forced one"""
    rho_l: float
    """the dual-observer damping rho_l of the design (rule 1)"""
    w1: float
    """first resonance sqrt(k/m) of the model [rad/s]"""
    margin: float
    """bandwidth margin of a design by simulation: f_n = f_crit / margin"""
    robust: bool
    """the "robust" variant (a search applies only to it)"""
    forced: dict
    """option -> value of every option the caller forced"""
    bandwidth_forced: bool
    a_forced: bool
    damping_forced: bool
    """l0 or rho_l forced (rho_l is then not searched)"""
    make: Callable
    """``make(f_n [Hz], a [1/s], rho_l) -> AISMCGains``: the rules at another bandwidth, gain and damping"""


def aismc_rules(model, *, fs: float = 20000.0, mode: str = "lqr", bandwidth: float | None = None,
                zeta: float | None = None, p_o: float | None = None, a: float | None = None,
                rho: float | None = None, rho_l: float | None = None, l0: float | None = None,
                l1: float | None = None, K0: float | None = None, mu: float | None = None,
                K_max: float | None = None, gamma: float | None = None, mu_bar: float | None = None,
                adaptive_law: str = "plestan", huang_dead_zone: bool = True, gamma_sigma: float = 0.0,
                T_f: float | None = None, tau_min: float | None = None, fixed_time_bandwidth: float | None = None,
                velocity_observer: str = "hgo", hgo_method: str = "euler", levant_L: float | None = None,
                switching: str = "sat", preview_samples: float = 0.0, notch_freq: float | None = None,
                z_bound: float | None = None, lag_compensation: float | None = None,
                layer_lag: float | None = None, axis: str = "x", variant: str = "robust",
                k_adapt: float | None = None) -> AISMCRules:
    """The §3.8 rules for ``model`` at the sampling rate ``fs`` [Hz] (see the module docstring):
    :class:`AISMCRules`, whose ``design`` is the rule design.

    ``model``: a :class:`StageParams` (nominal model), a :class:`Stage` (its nominal parameters of
    ``axis`` and its realism as design-time knowledge of lag and noise) or an identified model with
    ``.params``, ``.dead_time`` [s] and ``.noise_rms`` [m]. ``bandwidth`` is the LQR natural
    frequency f_n [Hz]; every other keyword is the :class:`AISMCGains` parameter of the same name
    (``rho_l`` sets l0 by rule 1, ``fixed_time_bandwidth`` is ``fixed_time_f_n``). ``None`` means
    "from the §3.8 rules". ``lag_compensation`` [s] and ``layer_lag`` [s]: None = 0.7 tau_loop and
    tau_loop + 2/p_o (HGO; tau_loop for Levant), 0 = METHOD Eq. (7) / §3.5 as written.

    ``variant``: "robust" (default) switches on the online stiffness estimate (``k_adapt`` =
    5 1/s unless given, running-mean window 0.15 Hz), keeps the bandwidth of a design by simulation at
    f_crit / 1.65 instead of f_crit / 1.3 (``margin``; a doubled mass halves the loop gains; measured on
    the twin: mass x2 unstable at 506 Hz, 0.59 per mille at 400 Hz) and, in LQR mode, places the HGO pole
    1.45 x higher (unless ``p_o`` is given); "as-written" is METHOD §3.8 as written: the rule design,
    ``k_adapt`` = 0 and ``lag_compensation`` = ``layer_lag`` = 0 (Eq. (7) and §3.5 literally) unless
    given. The gains record the variant (``AISMCGains.variant``).
    """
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
    wn_rule = min(WN_TAU / dm.tau_loop, F1_FRACTION * w1)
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
    return AISMCRules(design=gains_for(f0, po_for(f0), a_v, rho_l_v), model=dm, f_rule=f_rule, a_rule=a_rule, a=a_v,
                      rho_l=rho_l_v, w1=w1, margin=margin, robust=robust, forced=forced,
                      bandwidth_forced=f_forced is not None, a_forced=a_forced is not None,
                      damping_forced=l0 is not None or rho_l is not None,
                      make=lambda f_n, a_here, rho_l_here: gains_for(f_n, po_for(f_n), a_here, rho_l_here))


def design_aismc_rules(model, **options) -> AISMCGains:
    """The rule design of the AISMC (METHOD §3.8, no simulation): ``aismc_rules(model, **options).design``,
    the options as :func:`aismc_rules` (every keyword the same). ``ps.design_aismc`` (:mod:`piezostage.tuning.aismc`) starts
    from it and chooses the bandwidth by simulation unless ``auto=False``."""
    return aismc_rules(model, **options).design


design_aismc_rules.__signature__ = inspect.signature(aismc_rules).replace(return_annotation="AISMCGains")
