"""Adaptive integral sliding-mode control with an optimal nominal part and dual-observer
hysteresis compensation (AISMC) -- the paper's controller, METHOD §2-§4.

Control law (Eq. (7)), with e1 = y - x_d, e2 = x2_hat - x_d' (e = x - x_d)::

    u = [ m (x_d'' + v0 + v1) + c x2_hat + k y_p + Psi(y_p) + beta0 z0_p - beta1 sigma1 |x2_hat| z1_hat ] / g_u
    y_p = y + tau_p x2_hat,  z0_p = z0_hat + tau_p (sigma0 x2_hat - sigma1 |x2_hat| z0_hat)
          (lag compensation: the cancellation at the state when the voltage acts; tau_p = 0 is Eq. (7))
    v0 = -K_n(t) [e1, e2]                      (LQR, or the fixed-time terminal-constrained LQ table)
    s  = e2 - e2(0) - I,  I_k = I_{k-1} + T_s [v0_{k-1} + (g_u/m)(u^sat_{k-1} - u_{k-1})]   (causal, s(0) = 0)
    v1 = -K_b sat(s / phi_b),  K_b = min(K_hat + a tau_v |v0|, K_max),  phi_b = K_b / a
          (linear gain a inside the layer; tau_v = 0 gives METHOD §3.5, K_b = K_hat, phi_b = K_hat / a)
    K_hat: Plestan law dK/dt = gamma |s| sign(|s| - rho phi) (default) or Huang law gamma |s| with
           dead zone |s| <= rho phi and sigma-modification -gamma_sigma (K_hat - K_sigma);
           projected onto [mu, K_max] and frozen while the output is saturated.
    k_hat: optional online correction of the model's stiffness (k_adapt > 0; not in METHOD): Eq. (7)
           cancels (k + k_hat) y_p - k_hat mean(y), and
           dk_hat/dt = -k_adapt m dhat (y - mean y) / (var y + (y - mean y)^2 + eps^2) - k_leak k_hat,
           dhat = -v1 + c_z J (the disturbance the robust loops reject, J the dual observer's
           integral of s), both high-passed at k_window; projected onto k_bounds x k, frozen while
           saturated and for k_hold after the start. An error in k removes the nominal loop's
           position gain (k/m ~ 3.7e7 1/s^2 against k1 ~ 1e7 1/s^2), so this estimate is what keeps
           the loop when the true stiffness is 20-30 % off.

Per-sample algorithm (METHOD §4, in this order) in the compiled kernel :func:`aismc_step`:
1 measure (optional notch on y), 2 velocity observer (HGO Euler / alpha-beta, or Levant),
3 reference (given analytic derivatives, or backward differences of the samples when not given;
optional Taylor preview), 4 errors (store e2(0) at k = 0), 5 ISM integral and s, 6 dual observer
(semi-implicit Euler + projection), 7 adaptation (unless saturated at the previous sample),
8 nominal control, 9 robust part, 10 Eq. (7), 11 saturation, flag and stored values, 12 output.
The adaptation threshold stays rho K_hat / a (the transient layer K_b only widens the linear range
of v1 while the nominal control is large, e.g. after the start from rest with eps(0) != 0).

Safe action: a non-finite measurement (or reference) returns the last output voltage (``u_safe``
before the first valid sample) and leaves the whole state untouched, including the sample
counter (the fixed-time table then resumes one sample later).

The first valid sample initialises the velocity observer at x1_hat = y, x2_hat = 0 (stage at rest).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .._validation import choice, real
from ..errors import ParameterError
from ..models.hysteresis import check_input_play
from ..models.params import StageParams
from ..observers._kernels import (dual_observer_update, hgo_start, hgo_update, hysteresis_force, levant_start,
                                  levant_update)
from ._common import IP_SIZE, MAX_INPUT_PLAY, pack_input_play, play_forward, play_inverse, ref_derivatives
from .base import KernelBundle, KernelController
from .layout import Layout
from .lqr import fixed_time_gain_table, lqr_gains, lqr_weights

__all__ = ["AISMCGains", "AISMC", "aismc_step", "MODES", "VELOCITY_OBSERVERS", "ADAPTIVE_LAWS"]

MODES = ("lqr", "fixed-time")
#: old spellings of a mode, accepted as input (a controller file written before the rename) and stored as the new one
_OLD_MODES = {"fixed_time": "fixed-time"}


def check_mode(mode) -> str:
    """the nominal-law name ``mode`` checked against :data:`MODES` (the old spelling fixed_time reads as fixed-time)"""
    return choice("mode", _OLD_MODES.get(mode, mode) if isinstance(mode, str) else mode, MODES)
VELOCITY_OBSERVERS = ("hgo", "levant")
HGO_METHODS = ("euler", "alpha-beta")
ADAPTIVE_LAWS = ("plestan", "huang")
SWITCHING = ("sat", "tanh")
#: what AISMCGains.variant may say: the two design_aismc variants, or a gain set built by hand
GAIN_VARIANTS = ("robust", "as-written", "custom")
#: what AISMCGains.purpose may say: what ``design_aismc(purpose=...)`` shaped the loop for
PURPOSES = ("tracking", "learning")

# ---- packed parameters and state: one declaration each (binds _DT, ... here; the C enums P_*, S_*) --
PARAMS = Layout(f"""DT MODE K1 K2 VEL HGOM PO LL LAM1 LAM0 A RHO K0 MU KMAX GAM MUBAR LAW DZ GSIG KSIG L0 L1 ZB SW NP
                   NOTCH NB0 NB1 NB2 NA1 NA2 M C K P1 P3 P5 GU S0 S1 B0 B1 UMIN UMAX USAFE AW NTAB TAUP TAUV
                   KAD KLO KHI KLK LPY LPJ KEPS KN0 PLAY:{IP_SIZE}""",
                c_prefix="P_", tail="TAB", bind=globals())
# fixed-time gain table after the fixed fields: p[_TAB + 2k], p[_TAB + 2k + 1] = k1, k2 at sample k < p[_NTAB]
STATE = Layout(f"X1 X2 Z0 Z1 I E20 KH V0P UP USP SAT N R0:3 W1 W2 SV V1 E1 DK YM PV J DM PF:{MAX_INPUT_PLAY} WSP", c_prefix="S_",
               bind=globals())
_N_STATE = STATE.size

MONITORS = {"K_hat": _KH, "s": _SV, "z0_hat": _Z0, "z1_hat": _Z1, "v_hat": _X2, "saturated": _SAT,
            "v0": _V0P, "v1": _V1, "e1": _E1, "integral": _I, "stiffness_hat": _DK}


@nb.njit(cache=True)
def aismc_step(p, s, y, r, r_dot, r_ddot):
    """one AISMC period (METHOD §4 steps 1-12); returns the saturated DAC voltage [V]"""
    if not (math.isfinite(y) and math.isfinite(r)):
        return s[_USP]
    dt = p[_DT]
    first = s[_N] == 0.0
    # 1. measure (optional notch, Tustin biquad in transposed direct form II)
    if p[_NOTCH] > 0.0:
        if first:
            s[_W1] = (p[_NB1] - p[_NA1] + p[_NB2] - p[_NA2]) * y
            s[_W2] = (p[_NB2] - p[_NA2]) * y
        yf = p[_NB0] * y + s[_W1]
        s[_W1] = p[_NB1] * y - p[_NA1] * yf + s[_W2]
        s[_W2] = p[_NB2] * y - p[_NA2] * yf
        y = yf
    # 2. velocity observer
    if p[_VEL] == 0.0:
        if first:
            hgo_start(s, _X1, y)
        vh = hgo_update(s, _X1, y, p[_PO], dt, p[_HGOM])
    else:
        if first:
            levant_start(s, _X1, y)
        vh = levant_update(s, _X1, y, p[_LL], p[_LAM1], p[_LAM0], dt)
    # 3. reference
    rd, rdd = ref_derivatives(s, _R0, r, r_dot, r_ddot, dt)
    if p[_NP] > 0.0:
        h = p[_NP] * dt
        r = r + h * rd + 0.5 * h * h * rdd
        rd = rd + h * rdd
    # 4. errors
    e1 = y - r
    e2 = vh - rd
    m = p[_M]
    gu = p[_GU]
    # 5. ISM integral (causal forward rectangle with the saturation deficit) and s
    if first:
        s[_E20] = e2
        s[_I] = 0.0
    else:
        deficit = (s[_WSP] - s[_UP]) if p[_AW] > 0.0 else 0.0
        s[_I] += dt * (s[_V0P] + gu / m * deficit)
    sv = e2 - s[_E20] - s[_I]
    # 6. dual observer
    dual_observer_update(s, _Z0, vh, sv, p[_S0], p[_S1], p[_L0], p[_L1], p[_ZB], dt)
    # 7. adaptation (frozen while saturated)
    a = p[_A]
    K = s[_KH]
    if s[_SAT] == 0.0:
        asv = abs(sv)
        eps_s = p[_RHO] * K / a
        if p[_LAW] == 0.0:
            if K > p[_MU]:
                if asv > eps_s:
                    K += dt * p[_GAM] * asv
                elif asv < eps_s:
                    K -= dt * p[_GAM] * asv
            else:
                K += dt * p[_MUBAR]
        else:
            dk = 0.0
            if p[_DZ] == 0.0 or asv > eps_s:
                dk = p[_GAM] * asv
            dk -= p[_GSIG] * (K - p[_KSIG])
            K += dt * dk
        if K < p[_MU]:
            K = p[_MU]
        elif K > p[_KMAX]:
            K = p[_KMAX]
        s[_KH] = K
    # 8. nominal control
    k = int(s[_N])
    if p[_MODE] > 0.0 and k < int(p[_NTAB]):
        k1 = p[_TAB + 2 * k]
        k2 = p[_TAB + 2 * k + 1]
    else:
        k1 = p[_K1]
        k2 = p[_K2]
    v0 = -(k1 * e1 + k2 * e2)
    # 9. robust part: linear gain a inside the layer; the saturation level K_hat is raised by
    #    a tau_v |v0|, the part of a s that the lag tau_v of the nominal acceleration causes
    #    (transient layer), at most to K_max
    Kb = K
    if p[_TAUV] > 0.0:
        Kb = K + a * p[_TAUV] * abs(v0)
        if Kb > p[_KMAX]:
            Kb = max(K, p[_KMAX])
    q = sv * a / Kb
    if p[_SW] == 0.0:
        sw = 1.0 if q > 1.0 else (-1.0 if q < -1.0 else q)
    else:
        sw = math.tanh(q)
    v1 = -Kb * sw
    # 9b. stiffness estimation: normalised gradient of the disturbance the robust loops reject,
    #     dhat = -v1 + c_z J (J: the observer correction's integral of s), both high-passed (minus
    #     their running means at the rate LPY), against y - mean(y);
    #     projected onto [KLO, KHI], leakage KLK, frozen while saturated and for the first KN0 samples
    #     (the start from rest); mean(y) starts at the reference (k_adapt = 0: METHOD as written)
    if p[_KAD] > 0.0:
        if first:
            s[_YM] = r
            s[_PV] = 0.0
            s[_J] = 0.0
            s[_DM] = 0.0
        phi = y - s[_YM]
        s[_YM] += dt * p[_LPY] * phi
        s[_PV] += dt * p[_LPY] * (phi * phi - s[_PV])
        s[_J] = (s[_J] + dt * sv) / (1.0 + dt * (p[_LPJ] + p[_S1] * abs(vh)))
        dhat = -v1 + p[_B0] * p[_L0] / m * s[_J] - s[_DM]
        s[_DM] += dt * p[_LPY] * dhat
        if s[_SAT] == 0.0 and k >= p[_KN0]:
            kn = s[_DK] - dt * (p[_KAD] * m * dhat * phi / (s[_PV] + phi * phi + p[_KEPS]) + p[_KLK] * s[_DK])
            if kn < p[_KLO]:
                kn = p[_KLO]
            elif kn > p[_KHI]:
                kn = p[_KHI]
            s[_DK] = kn
    # 10. Eq. (7)
    #     the stiffness and hysteresis terms are evaluated at the state predicted tau_p ahead
    #     (lag compensation; tau_p = 0 is Eq. (7) as written)
    tp = p[_TAUP]
    yc = y + tp * vh
    y2 = yc * yc
    psi = yc * (p[_P1] + y2 * (p[_P3] + y2 * p[_P5]))
    z0c = s[_Z0]
    if tp > 0.0:
        z0c += tp * (p[_S0] * vh - p[_S1] * abs(vh) * z0c)
    fz = hysteresis_force(z0c, s[_Z1], vh, p[_B0], p[_B1], p[_S1])
    u = (m * (rdd + v0 + v1) + p[_C] * vh + p[_K] * yc + s[_DK] * (yc - s[_YM]) + psi + fz) / gu
    # 10b. input-side play hysteresis of the model (if any): the voltage whose play output is u
    uc = play_inverse(p, _PLAY, s, _PF, u)
    # 11. saturation
    if uc > p[_UMAX]:
        us = p[_UMAX]
        s[_SAT] = 1.0
    elif uc < p[_UMIN]:
        us = p[_UMIN]
        s[_SAT] = -1.0
    elif uc == uc:
        us = uc
        s[_SAT] = 0.0
    else:  # non-finite intermediate (only for absurd inputs): safe action
        us = s[_USP]
        u = s[_WSP]
        s[_SAT] = 0.0
    s[_V0P] = v0
    s[_UP] = u
    s[_USP] = us
    # the play output of the applied voltage (the ISM deficit is taken after the plays)
    s[_WSP] = play_forward(p, _PLAY, s, _PF, us)
    s[_SV] = sv
    s[_V1] = v1
    s[_E1] = e1
    s[_N] = k + 1.0
    # 12. output
    return us


def _notch_coefficients(f: float, q: float, fs: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of the Tustin (pre-warped) notch (s^2 + w^2)/(s^2 + (w/q) s + w^2)"""
    w = 2 * math.pi * f
    K = w / math.tan(w / (2 * fs))
    a0 = K * K + w * K / q + w * w
    b0 = (K * K + w * w) / a0
    b1 = 2 * (w * w - K * K) / a0
    return b0, b1, b0, b1, (K * K - w * K / q + w * w) / a0


@dataclass(frozen=True, slots=True, kw_only=True)
class AISMCGains:
    """Every parameter of the AISMC (METHOD §3.8) plus the nominal model used by Eq. (7).

    Field defaults are the METHOD §3.8 values at 20 kHz; ``design_aismc`` applies the rules at any
    sampling rate and tunes the bandwidth by simulation. ``None`` fields are resolved from the rules
    in ``__post_init__`` (l0 from rho_l = 0.5, z_bound = 1.5 sigma0/sigma1, u_safe = u_min,
    huang K_sigma = K0).
    """

    model: StageParams
    """nominal model (m, c, k, Psi, g_u, sigma0, sigma1, beta0, beta1, u_min, u_max) of Eq. (7)"""
    fs: float = 20000.0
    """sampling rate [Hz]"""
    mode: str = "lqr"
    """nominal law: "lqr" (infinite horizon) or "fixed-time" (terminal-constrained LQ, then LQR)"""
    f_n: float = 400.0
    """LQR closed-loop natural frequency [Hz]"""
    zeta: float = 1.0 / math.sqrt(2.0)
    """LQR closed-loop damping ratio [-] (>= 1/sqrt(2))"""
    T_f: float = 2e-3
    """fixed-time mode: final time of the terminal constraint, from the first sample [s]"""
    tau_min: float = 5e-4
    """fixed-time mode: time-to-go at which the LQR gains take over [s]"""
    fixed_time_f_n: float = 150.0
    """fixed-time mode: natural frequency [Hz] of the LQR design whose Q weights the LQ cost (0: Q = 0)"""
    velocity_observer: str = "hgo"
    """"hgo" (high-gain observer) or "levant" (robust exact differentiator)"""
    hgo_method: str = "euler"
    """HGO discretisation: "euler" (explicit Euler) or "alpha-beta" (predictor-corrector)"""
    p_o: float = 2 * math.pi * 2000.0
    """HGO double pole [rad/s] (p_o T_s <= 1)"""
    levant_L: float = 10.0
    """Levant differentiator Lipschitz constant L >= sup|x''| [m/s^2]"""
    levant_lambda1: float = 1.5
    """Levant gain lambda1 [-]"""
    levant_lambda0: float = 1.1
    """Levant gain lambda0 [-]"""
    a: float = 5000.0
    """linear gain inside the boundary layer a = K_hat/phi [1/s] (a T_s in [0.1, 0.3])"""
    rho: float = 0.5
    """adaptation threshold ratio eps_s/phi [-]"""
    K0: float = 50.0
    """initial adaptive gain K_hat(0) [m/s^2]"""
    mu: float = 5.0
    """floor of K_hat [m/s^2] (drift rule mu >= 3 sigma_s a / rho)"""
    K_max: float = 2000.0
    """ceiling of K_hat [m/s^2]"""
    gamma: float = 2e5
    """adaptation rate [1/s^2] (gamma = a / tau_K)"""
    mu_bar: float = 500.0
    """Plestan law: growth rate of K_hat while K_hat <= mu [m/s^3]"""
    adaptive_law: str = "plestan"
    """"plestan" (up and down, threshold eps_s) or "huang" (gamma |s|, dead zone, sigma-modification)"""
    huang_dead_zone: bool = True
    """Huang law: no adaptation while |s| <= eps_s"""
    gamma_sigma: float = 0.0
    """Huang law: sigma-modification rate [1/s] (0 = off)"""
    K_sigma: float | None = None
    """Huang law: level the sigma-modification pulls K_hat to [m/s^2] (None = K0)"""
    l0: float | None = None
    """dual-observer correction gain of z0 [-] (None: rho_l m a^2/(4 beta0) with rho_l = 0.5)"""
    l1: float = 2e3
    """dual-observer correction gain of z1 [s/m]"""
    z_bound: float | None = None
    """projection bound of z0_hat, z1_hat [m] (None: 1.5 sigma0/sigma1)"""
    switching: str = "sat"
    """robust-part switching function: "sat" or "tanh" of s/phi"""
    preview_samples: float = 0.0
    """reference preview n_p [samples] (Taylor extrapolation of the reference; 0 = off)"""
    notch_freq: float = 0.0
    """optional notch on y at this frequency [Hz] (0 = off)"""
    notch_q: float = 2.0
    """quality factor of the notch [-]"""
    anti_windup: bool = True
    """feed the saturation deficit into the ISM integral (METHOD §3.9)"""
    lag_compensation: float = 0.0
    """prediction horizon tau_p [s] of the model cancellation: the stiffness and hysteresis terms of
    Eq. (7) use y + tau_p x2_hat and z0_hat + tau_p dz0/dt, the state when the voltage acts
    (design_aismc: 0.7 of the loop lag; 0 = Eq. (7) as written)"""
    layer_lag: float = 0.0
    """lag tau_v [s] from the nominal acceleration to the measured velocity: the robust part saturates
    at K_hat + a tau_v |v0| (capped at K_max), so that the part of s caused by that lag during a
    transient stays inside the boundary layer (design_aismc: loop lag + 2/p_o; 0 = METHOD §3.5 as
    written)"""
    k_adapt: float = 0.0
    """rate [1/s] of the online stiffness estimate k_hat (the correction to the model's k that Eq. (7)
    cancels; a normalised gradient of the disturbance the robust loops reject against y - mean(y),
    so the rate is the inverse time constant of its convergence; 0 = off, METHOD as written)"""
    k_bounds: tuple = (-0.5, 0.5)
    """projection bounds of the stiffness correction, relative to the model's k [-]"""
    k_leak: float = 0.0
    """leakage of the stiffness correction towards 0 [1/s]"""
    k_window: float = 2 * math.pi
    """rate [1/s] of the running mean and variance of y (and of the leak of the disturbance
    integral) that the stiffness estimate uses: a high-pass about k_window / (2 pi) Hz"""
    k_excitation: float = 1e-6
    """excitation floor [m]: the normalised gradient divides by var(y) + k_excitation^2, so the
    estimate stands still while the stage stands still"""
    k_hold: float = 0.01
    """the stiffness estimate starts this long after the first sample [s] (the start from rest is no
    information about the stiffness)"""
    u_safe: float | None = None
    """output before the first valid measurement [V] (None: model.u_min)"""
    input_play: tuple = ()
    """the model's input-side play operators ((radius [V], weight [-]), ...), at most 8 (an identified
    ``input_hysteresis="play"`` model): the output is the voltage whose play output w0 u + sum_i w_i
    F_{r_i}[u] is the Eq. (7) voltage (the analytic inverse Prandtl-Ishlinskii operator); () = none"""
    variant: str = "custom"
    """the design rule that produced these gains (provenance only; the law is set by the fields above):
    "robust" and "as-written" (``design_aismc(variant=...)``), "custom" for a gain set built by hand"""
    purpose: str = "tracking"
    """what the design shaped the loop for (provenance only): "tracking" (the feedback tracks the
    reference) or "learning" (a learned feedforward tracks; the feedback is shaped to pass less sensor
    noise, ``design_aismc(purpose="learning")``)"""

    def __post_init__(self):
        st = lambda name, v: object.__setattr__(self, name, v)  # noqa: E731
        if not isinstance(self.model, StageParams):
            raise ParameterError(f"model must be a StageParams, got {type(self.model).__name__}")
        fs = real("fs", self.fs, low=100.0, high=1e6)
        st("fs", fs)
        dt = 1.0 / fs
        st("mode", check_mode(self.mode))
        st("velocity_observer", choice("velocity_observer", self.velocity_observer, VELOCITY_OBSERVERS))
        st("hgo_method", choice("hgo_method", self.hgo_method, HGO_METHODS))
        st("adaptive_law", choice("adaptive_law", self.adaptive_law, ADAPTIVE_LAWS))
        st("switching", choice("switching", self.switching, SWITCHING))
        st("f_n", real("f_n", self.f_n, positive=True))
        st("zeta", real("zeta", self.zeta))
        if self.zeta < 1 / math.sqrt(2) - 1e-12:
            raise ParameterError(f"zeta must be >= 1/sqrt(2) = 0.7071, got {self.zeta!r}")
        st("T_f", real("T_f", self.T_f, positive=True))
        st("tau_min", real("tau_min", self.tau_min, positive=True))
        if self.tau_min >= self.T_f:
            raise ParameterError(f"tau_min must be < T_f, got tau_min={self.tau_min!r}, T_f={self.T_f!r}")
        st("fixed_time_f_n", real("fixed_time_f_n", self.fixed_time_f_n, nonnegative=True))
        st("p_o", real("p_o", self.p_o, positive=True))
        if self.p_o * dt >= 2.0:
            raise ParameterError(f"p_o*T_s must be < 2 for a stable HGO, got p_o*T_s = {self.p_o * dt:.3g} "
                                 f"(p_o = {self.p_o:.6g} rad/s at fs = {fs:g} Hz)")
        for name in ("levant_L", "levant_lambda1", "levant_lambda0", "a", "rho", "K0", "mu", "K_max", "mu_bar"):
            st(name, real(name, getattr(self, name), positive=True))
        if self.a * dt >= 1.0:
            raise ParameterError(f"a*T_s must be < 1, got {self.a * dt:.3g} (a = {self.a:g} 1/s at fs = {fs:g} Hz)")
        st("gamma", real("gamma", self.gamma, nonnegative=True))
        st("gamma_sigma", real("gamma_sigma", self.gamma_sigma, nonnegative=True))
        if not self.mu <= self.K0 <= self.K_max:
            raise ParameterError(f"need mu <= K0 <= K_max, got mu={self.mu!r}, K0={self.K0!r}, K_max={self.K_max!r}")
        st("K_sigma", self.K0 if self.K_sigma is None else real("K_sigma", self.K_sigma, nonnegative=True))
        mdl = self.model
        if self.l0 is None:
            st("l0", 0.5 * mdl.m * self.a**2 / (4 * mdl.beta0) if mdl.beta0 > 0 else 0.0)
        else:
            st("l0", real("l0", self.l0, nonnegative=True))
        st("l1", real("l1", self.l1, nonnegative=True))
        if self.z_bound is None:
            zb = 1.5 * mdl.z_sat if mdl.sigma1 > 0 else 1.0
            st("z_bound", zb)
        else:
            st("z_bound", real("z_bound", self.z_bound, positive=True))
        st("preview_samples", real("preview_samples", self.preview_samples, low=0.0, high=100.0))
        st("notch_freq", real("notch_freq", self.notch_freq, nonnegative=True))
        if self.notch_freq >= fs / 2:
            raise ParameterError(f"notch_freq must be below the Nyquist frequency {fs / 2:g} Hz, got {self.notch_freq!r}")
        st("notch_q", real("notch_q", self.notch_q, positive=True))
        for name in ("huang_dead_zone", "anti_windup"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"{name} must be True or False, got {getattr(self, name)!r}")
        st("lag_compensation", real("lag_compensation", self.lag_compensation, low=0.0, high=1e-2))
        st("layer_lag", real("layer_lag", self.layer_lag, low=0.0, high=1e-2))
        st("k_adapt", real("k_adapt", self.k_adapt, low=0.0, high=0.5 * fs))
        kb = self.k_bounds
        if not (isinstance(kb, (tuple, list)) and len(kb) == 2):
            raise ParameterError(f"k_bounds must be a (low, high) pair of relative stiffness corrections, got {kb!r}")
        kb = (real("k_bounds[0]", kb[0], low=-0.9, high=0.0), real("k_bounds[1]", kb[1], low=0.0, high=10.0))
        st("k_bounds", kb)
        st("k_leak", real("k_leak", self.k_leak, nonnegative=True))
        st("k_window", real("k_window", self.k_window, positive=True, high=0.5 * fs))
        st("k_excitation", real("k_excitation", self.k_excitation, positive=True))
        st("k_hold", real("k_hold", self.k_hold, nonnegative=True))
        us = mdl.u_min if self.u_safe is None else self.u_safe
        st("u_safe", real("u_safe", us, low=mdl.u_min, high=mdl.u_max))
        st("variant", choice("variant", self.variant, GAIN_VARIANTS))
        st("input_play", check_input_play(self.input_play))
        pack_input_play(self.input_play)  # the count and distinct radii the kernel needs
        st("purpose", choice("purpose", self.purpose, PURPOSES))

    # -- derived ----------------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """sample period T_s [s]"""
        return 1.0 / self.fs

    @property
    def lqr_gains(self) -> np.ndarray:
        """[k1 (1/s^2), k2 (1/s)] of the LQR nominal law"""
        return lqr_gains(self.f_n, self.zeta)

    def gain_table(self) -> np.ndarray:
        """fixed-time gain table (n, 2) for t_k = k T_s (empty in "lqr" mode)"""
        if self.mode != "fixed-time":
            return np.zeros((0, 2))
        Q = None if self.fixed_time_f_n == 0 else lqr_weights(self.fixed_time_f_n, self.zeta)[0]
        return fixed_time_gain_table(fs=self.fs, T_f=self.T_f, tau_min=self.tau_min, Q=Q)

    @property
    def c_z(self) -> float:
        """integral gain of the s-loop through the dual observer, beta0 l0 / m [1/s^2]"""
        return self.model.beta0 * self.l0 / self.model.m

    def replace(self, **changes) -> "AISMCGains":
        return dataclasses.replace(self, **changes)

    def pack(self) -> np.ndarray:
        """the packed parameter vector of :func:`aismc_step`"""
        tab = self.gain_table()
        p = np.zeros(_TAB + 2 * tab.shape[0])
        mdl = self.model
        p[_DT] = self.dt
        p[_MODE] = 1.0 if self.mode == "fixed-time" else 0.0
        p[_K1], p[_K2] = self.lqr_gains
        p[_VEL] = 0.0 if self.velocity_observer == "hgo" else 1.0
        p[_HGOM] = 0.0 if self.hgo_method == "euler" else 1.0
        p[_PO] = self.p_o
        p[_LL], p[_LAM1], p[_LAM0] = self.levant_L, self.levant_lambda1, self.levant_lambda0
        p[_A], p[_RHO] = self.a, self.rho
        p[_K0], p[_MU], p[_KMAX], p[_GAM], p[_MUBAR] = self.K0, self.mu, self.K_max, self.gamma, self.mu_bar
        p[_LAW] = 0.0 if self.adaptive_law == "plestan" else 1.0
        p[_DZ] = 1.0 if self.huang_dead_zone else 0.0
        p[_GSIG], p[_KSIG] = self.gamma_sigma, self.K_sigma
        p[_L0], p[_L1], p[_ZB] = self.l0, self.l1, self.z_bound
        p[_SW] = 0.0 if self.switching == "sat" else 1.0
        p[_NP] = self.preview_samples
        if self.notch_freq > 0:
            p[_NOTCH] = 1.0
            p[_NB0], p[_NB1], p[_NB2], p[_NA1], p[_NA2] = _notch_coefficients(self.notch_freq, self.notch_q, self.fs)
        p[_M], p[_C], p[_K] = mdl.m, mdl.c, mdl.k
        p[_P1], p[_P3], p[_P5] = mdl.psi
        p[_GU], p[_S0], p[_S1], p[_B0], p[_B1] = mdl.g_u, mdl.sigma0, mdl.sigma1, mdl.beta0, mdl.beta1
        p[_UMIN], p[_UMAX], p[_USAFE] = mdl.u_min, mdl.u_max, self.u_safe
        p[_AW] = 1.0 if self.anti_windup else 0.0
        p[_TAUP] = self.lag_compensation
        p[_TAUV] = self.layer_lag
        p[_KAD] = self.k_adapt
        p[_KLO], p[_KHI] = self.k_bounds[0] * mdl.k, self.k_bounds[1] * mdl.k
        p[_KLK] = self.k_leak
        p[_LPY] = p[_LPJ] = self.k_window
        p[_KEPS] = self.k_excitation ** 2
        p[_KN0] = round(self.k_hold * self.fs)
        p[_PLAY:_PLAY + IP_SIZE] = pack_input_play(self.input_play)
        p[_NTAB] = tab.shape[0]
        p[_TAB:] = tab.ravel()
        return p

    def state0(self) -> np.ndarray:
        s = np.zeros(_N_STATE)
        s[_KH] = self.K0
        s[_UP] = s[_USP] = s[_WSP] = self.u_safe
        s[_PF:_PF + MAX_INPUT_PLAY] = self.u_safe  # the plays at rest on the held output
        return s

    # -- JSON -------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-friendly dict: {"kind": "aismc", "model": StageParams.to_dict(), every field}"""
        out = {"kind": "aismc"}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.to_dict() if f.name == "model" else v
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "AISMCGains":
        """inverse of :meth:`to_dict`; unknown keys are an error

        ``d``: the dict of :meth:`to_dict`.
        """
        d = dict(d)
        kind = d.pop("kind", "aismc")
        if kind != "aismc":
            raise ParameterError(f"not an AISMC gain set: kind={kind!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ParameterError(f"unknown AISMC gain field(s) {unknown}; expected some of {sorted(names)}")
        if "model" not in d:
            raise ParameterError("an AISMC gain set needs its nominal 'model'")
        model = d.pop("model")
        d["model"] = model if isinstance(model, StageParams) else StageParams.from_dict(model)
        return cls(**d)


class AISMC(KernelController):
    """The paper's controller (see module docstring); implements the controller protocol.

    ``step(y, r, r_dot=None, r_ddot=None) -> u``: measurement y [m], reference r [m] and its
    derivatives [m/s, m/s^2]; when they are not given they are derived from the reference samples
    by backward differences. Returns the DAC voltage [V] clipped to [u_min, u_max].
    Monitors: K_hat, s, z0_hat, z1_hat, v_hat, saturated, v0, v1, e1, integral, stiffness_hat (the online
    stiffness correction [N/m], 0 when k_adapt = 0).
    """

    def __init__(self, gains: AISMCGains):
        if not isinstance(gains, AISMCGains):
            raise ParameterError(f"gains must be an AISMCGains (see design_aismc), got {type(gains).__name__}")
        self.gains = gains
        super().__init__(KernelBundle(aismc_step, gains.pack(), gains.state0(), dict(MONITORS)), gains.dt)

    @property
    def u_range(self) -> tuple[float, float]:
        """(u_min, u_max) [V]"""
        return self.gains.model.u_min, self.gains.model.u_max

    def frozen_for_linearization(self) -> "AISMC":
        """the controller the frequency-domain analysis linearises: the online stiffness estimate
        frozen at 0 (its gradient is second order about an equilibrium; without the freeze the
        running mean of y, still settling, makes finite differences see a spurious adaptive loop)"""
        return self if self.gains.k_adapt == 0 else AISMC(self.gains.replace(k_adapt=0.0))

    def __repr__(self):
        g = self.gains
        return f"AISMC(fs={g.fs:g}, mode={g.mode!r}, f_n={g.f_n:.4g} Hz, a={g.a:.4g}, p_o={g.p_o:.4g})"
