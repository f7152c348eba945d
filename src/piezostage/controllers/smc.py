"""Conventional sliding-mode baselines: B2 (fixed gain, PID-type surface) and B3 (B2 + inverse
Prandtl-Ishlinskii feedforward), exactly as METHOD §5.

B2, per sample (e = x - x_d, measured y in the stiffness terms, HGO velocity x2_hat, §2.1)::

    e_k   = y_k - r_k,   edot_k = x2_hat_k - r_dot_k
    I_k   = I_{k-1} + T_s e_k              ("textbook" surface: the current sample enters the integral;
                                            conditional integration while the output is saturated)
    s_k   = edot_k + lambda1 e_k + lambda0 I_k
    w_c   = [m (r_ddot - lambda1 edot - lambda0 e - K sat(s/phi)) + c x2_hat + k y + Psi(y)] / g_u
    u_k   = clip(w_c, u_min, u_max)         (B2)
    u_k   = clip(Gamma^-1[w_c] + u_0, u_min, u_max)   (B3, Gamma^-1[w] = p0' w + sum_i p_i' F_{r_i}[w])

with lambda1 = sqrt(2) w_s, lambda0 = w_s^2 (w_s = 2 pi 400 rad/s by default), a fixed switching
gain K [m/s^2] and boundary layer phi [m/s]; phi = 0 is the pure sign law (variant B2-sign). There
is no hysteresis state in B2; B3's inverse operator is the direct inverse identified over the
operating range (:func:`piezostage.controllers.baselines.design_smc_pi`).

Both kernels share the high-gain observer of the AISMC
(:func:`piezostage.observers._kernels.hgo_update`), the saturation and the nominal model. When
``r_dot`` / ``r_ddot`` are not given they are derived from the reference samples
(:func:`~piezostage.controllers._common.ref_derivatives`). Safe action on a non-finite measurement or
reference: hold the last output voltage (``u_safe`` before the first valid sample), state untouched.

Units: lambda1 [1/s], lambda0 [1/s^2], K [m/s^2], phi [m/s], observer_pole [rad/s], voltages [V].
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .._validation import real
from ..errors import ParameterError
from ..models.hysteresis.prandtl_ishlinskii import pi_step
from ..models.params import StageParams
from ..observers._kernels import hgo_start, hgo_update
from ..observers.hgo import HGO_METHODS
from ._common import clip, ref_derivatives
from .base import KernelBundle, KernelController, check_gain_fields
from .layout import Layout

__all__ = ["SMCGains", "SMC", "SMCPIGains", "SMCPI", "smc_step", "smc_pi_step"]

# ---- packed parameters and state (binds _DT, ... here; the C enums P_*, S_*) ---------------------
PARAMS = Layout("DT L1 L0 K PHI PO HM UMIN UMAX USAFE AW M C KS P1 P3 P5 GU", c_prefix="P_", bind=globals())
_N_P = PARAMS.size  # B2 parameter vector length
# B3: B2's parameters, the inverse Prandtl-Ishlinskii operator, then its weights and thresholds (2 n values)
PI_PARAMS = PARAMS.extend("PI_P0 PI_N PI_OFF", tail="PI_W0", bind=globals())
# state of B2 and B3 (B3: the play-operator states follow from _PLAY0)
STATE = Layout("X1 X2 I UP SAT N R0:3 S WC", c_prefix="S_", tail="PLAY0", bind=globals())
_N_STATE = STATE.size
MONITORS = {"s": _S, "x2_hat": _X2, "w_c": _WC}


@nb.njit(cache=True, inline="always")
def _smc_linear(p, s, y, r, r_dot, r_ddot):
    """B2's 'linear' output w_c [V] (before saturation); updates the observer, integral and monitors"""
    dt = p[_DT]
    rd, rdd = ref_derivatives(s, _R0, r, r_dot, r_ddot, dt)
    if s[_N] == 0.0:
        hgo_start(s, _X1, y)
    x2 = hgo_update(s, _X1, y, p[_PO], dt, p[_HM])
    e = y - r
    ed = x2 - rd
    sat = s[_SAT]
    # conditional integration: do not integrate an error that pushes further into the active limit
    if not (p[_AW] > 0.0 and ((sat > 0.0 and e < 0.0) or (sat < 0.0 and e > 0.0))):
        s[_I] += dt * e
    l1 = p[_L1]
    l0 = p[_L0]
    sv = ed + l1 * e + l0 * s[_I]
    s[_S] = sv
    phi = p[_PHI]
    if phi > 0.0:
        sw = clip(sv / phi, -1.0, 1.0)
    else:
        sw = 1.0 if sv > 0.0 else (-1.0 if sv < 0.0 else 0.0)
    v = rdd - l1 * ed - l0 * e - p[_K] * sw
    y2 = y * y
    psi = y * (p[_P1] + y2 * (p[_P3] + y2 * p[_P5]))
    w = (p[_M] * v + p[_C] * x2 + p[_KS] * y + psi) / p[_GU]
    s[_WC] = w
    return w


@nb.njit(cache=True, inline="always")
def _finish(p, s, u):
    us = clip(u, p[_UMIN], p[_UMAX])
    s[_SAT] = 1.0 if u > p[_UMAX] else (-1.0 if u < p[_UMIN] else 0.0)
    s[_UP] = us
    s[_N] += 1.0
    return us


@nb.njit(cache=True)
def smc_step(p, s, y, r, r_dot, r_ddot):
    """B2 kernel: conventional SMC with fixed gain (see module docstring)"""
    if not math.isfinite(y) or not math.isfinite(r):
        return s[_UP]
    w = _smc_linear(p, s, y, r, r_dot, r_ddot)
    return _finish(p, s, w)


@nb.njit(cache=True)
def smc_pi_step(p, s, y, r, r_dot, r_ddot):
    """B3 kernel: B2's linear output through the inverse Prandtl-Ishlinskii operator"""
    if not math.isfinite(y) or not math.isfinite(r):
        return s[_UP]
    w = _smc_linear(p, s, y, r, r_dot, r_ddot)
    n = int(p[_PI_N])
    u = pi_step(p[_PI_P0], p[_PI_W0:_PI_W0 + n], p[_PI_W0 + n:_PI_W0 + 2 * n], s[_PLAY0:_PLAY0 + n], w)
    return _finish(p, s, u + p[_PI_OFF])


# ------------------------------------------------------------------------------------------------
def _nominal(name, value) -> StageParams:
    if not isinstance(value, StageParams):
        raise ParameterError(f"{name} must be a StageParams (the nominal model), got {type(value).__name__}")
    return value


@dataclass(frozen=True, slots=True, kw_only=True)
class SMCGains:
    """Gains of the conventional SMC (B2). ``model`` is the nominal model of the equivalent control."""

    fs: float
    """sampling rate [Hz]"""
    model: StageParams
    """nominal stage model (m, c, k, Psi, g_u) used in the control law"""
    lambda1: float
    """surface coefficient on e, sqrt(2) w_s [1/s]"""
    lambda0: float
    """surface coefficient on the integral of e, w_s^2 [1/s^2]"""
    K: float
    """fixed switching gain [m/s^2]"""
    phi: float
    """boundary-layer width [m/s]; 0 = sign law (variant B2-sign)"""
    observer_pole: float
    """high-gain observer pole p_o [rad/s] (p_o T_s <= 1)"""
    observer_method: str = "euler"
    """HGO discretisation: 'euler' or 'alpha-beta'"""
    anti_windup: bool = True
    """conditional integration of the surface integral while the output is saturated"""
    u_min: float = 0.0
    """lowest output voltage [V]"""
    u_max: float = 7.5
    """highest output voltage [V]"""
    u_safe: float = 0.0
    """output held when the first measurement is non-finite [V]"""

    def __post_init__(self):
        fs = real("fs", self.fs, low=1.0, high=1e6)
        object.__setattr__(self, "fs", fs)
        _nominal("model", self.model)
        for name in ("lambda1", "lambda0", "K", "observer_pole"):
            object.__setattr__(self, name, real(name, getattr(self, name), positive=True))
        object.__setattr__(self, "phi", real("phi", self.phi, nonnegative=True))
        if self.observer_method not in HGO_METHODS:
            raise ParameterError(f"observer_method must be one of {sorted(HGO_METHODS)}, got {self.observer_method!r}")
        if self.observer_pole / fs >= 2.0:
            raise ParameterError(f"observer_pole*T_s must be < 2 for a stable observer, got {self.observer_pole / fs:.3g}")
        lo, hi = real("u_min", self.u_min), real("u_max", self.u_max)
        if hi <= lo:
            raise ParameterError(f"u_max must be > u_min, got u_min={lo}, u_max={hi}")
        object.__setattr__(self, "u_safe", real("u_safe", self.u_safe, low=lo, high=hi))
        object.__setattr__(self, "anti_windup", bool(self.anti_windup))

    @property
    def sign(self) -> bool:
        """True for the pure sign law (phi = 0, variant B2-sign)"""
        return self.phi == 0.0

    @property
    def layer_gain(self) -> float:
        """linear gain inside the layer a = K/phi [1/s] (inf for the sign law)"""
        return math.inf if self.phi == 0.0 else self.K / self.phi

    @property
    def surface_bandwidth(self) -> float:
        """w_s / (2 pi) = sqrt(lambda0) / (2 pi) [Hz]"""
        return math.sqrt(self.lambda0) / (2 * math.pi)

    def pack(self) -> np.ndarray:
        p = np.zeros(_N_P)
        p[_DT] = 1.0 / self.fs
        p[_L1], p[_L0], p[_K], p[_PHI] = self.lambda1, self.lambda0, self.K, self.phi
        p[_PO], p[_HM] = self.observer_pole, HGO_METHODS[self.observer_method]
        p[_UMIN], p[_UMAX], p[_USAFE] = self.u_min, self.u_max, self.u_safe
        p[_AW] = 1.0 if self.anti_windup else 0.0
        mo = self.model
        p[_M], p[_C], p[_KS] = mo.m, mo.c, mo.k
        p[_P1], p[_P3], p[_P5] = mo.psi
        p[_GU] = mo.g_u
        return p

    def replace(self, **changes) -> "SMCGains":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready dict (SI units; the model as :meth:`StageParams.to_dict`)"""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SMCGains":
        """inverse of :meth:`to_dict` (``d``); unknown keys are an error"""
        d = dict(d)
        if "model" not in d:
            raise ParameterError("SMC gains need 'model' (the nominal StageParams)")
        d["model"] = StageParams.from_dict(d["model"])
        check_gain_fields(cls, d, "SMC")
        return cls(**d)


class SMC(KernelController):
    """Conventional sliding-mode controller with fixed gain (baseline B2); controller protocol."""

    def __init__(self, gains: SMCGains):
        if not isinstance(gains, SMCGains):
            raise ParameterError(f"gains must be a SMCGains, got {type(gains).__name__}")
        self.gains = gains
        s0 = np.zeros(_N_STATE)
        s0[_UP] = gains.u_safe
        super().__init__(KernelBundle(smc_step, gains.pack(), s0, dict(MONITORS)),
                         1.0 / gains.fs)


@dataclass(frozen=True, slots=True, kw_only=True)
class SMCPIGains:
    """Gains of B3: the B2 law (``smc``) followed by the direct inverse PI operator
    u = pi_p0 w + sum_i pi_weights[i] F_{pi_thresholds[i]}[w] + pi_offset (w and u in V)."""

    smc: SMCGains
    """the B2 part (with the reduced switching gain)"""
    pi_p0: float
    """linear weight p0' of the inverse operator [-]"""
    pi_weights: tuple
    """play-operator weights p_i' [-]"""
    pi_thresholds: tuple
    """play-operator thresholds r_i [V] (>= 0)"""
    pi_offset: float = 0.0
    """constant voltage offset of the identified inverse [V]"""
    span: tuple = (10e-6, 40e-6)
    """displacement interval the inverse was identified over [m] (documentation)"""

    def __post_init__(self):
        if not isinstance(self.smc, SMCGains):
            raise ParameterError(f"smc must be a SMCGains, got {type(self.smc).__name__}")
        object.__setattr__(self, "pi_p0", real("pi_p0", self.pi_p0))
        object.__setattr__(self, "pi_offset", real("pi_offset", self.pi_offset))
        w = np.asarray(self.pi_weights, dtype=float).ravel()
        r = np.asarray(self.pi_thresholds, dtype=float).ravel()
        if w.shape != r.shape or w.size < 1:
            raise ParameterError(f"pi_weights and pi_thresholds must be non-empty and of one length, got {w.size} and {r.size}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(r))):
            raise ParameterError("pi_weights and pi_thresholds must be finite")
        if np.any(r < 0):
            raise ParameterError(f"pi_thresholds must be >= 0, got {r.tolist()}")
        object.__setattr__(self, "pi_weights", tuple(float(v) for v in w))
        object.__setattr__(self, "pi_thresholds", tuple(float(v) for v in r))
        sp = tuple(real("span", v) for v in self.span)
        if len(sp) != 2 or not sp[1] > sp[0]:
            raise ParameterError(f"span must be (x_lo, x_hi) with x_hi > x_lo [m], got {self.span!r}")
        object.__setattr__(self, "span", sp)

    @property
    def fs(self) -> float:
        return self.smc.fs

    @property
    def n_operators(self) -> int:
        return len(self.pi_weights)

    def pack(self) -> np.ndarray:
        n = self.n_operators
        p = np.zeros(_PI_W0 + 2 * n)
        p[:_N_P] = self.smc.pack()
        p[_PI_P0] = self.pi_p0
        p[_PI_N] = n
        p[_PI_OFF] = self.pi_offset
        p[_PI_W0:_PI_W0 + n] = self.pi_weights
        p[_PI_W0 + n:] = self.pi_thresholds
        return p

    def inverse_operator(self):
        """the inverse operator w -> u - pi_offset as a :class:`~piezostage.models.hysteresis.PrandtlIshlinskii`"""
        from ..models.hysteresis.prandtl_ishlinskii import PrandtlIshlinskii

        return PrandtlIshlinskii.from_arrays(self.pi_p0, self.pi_weights, self.pi_thresholds)

    def replace(self, **changes) -> "SMCPIGains":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {"smc": self.smc.to_dict(), "pi_p0": self.pi_p0, "pi_weights": list(self.pi_weights),
                "pi_thresholds": list(self.pi_thresholds), "pi_offset": self.pi_offset, "span": list(self.span)}

    @classmethod
    def from_dict(cls, d: dict) -> "SMCPIGains":
        """inverse of :meth:`to_dict` (``d``); unknown keys are an error"""
        d = dict(d)
        check_gain_fields(cls, d, "SMC-PI")
        if "smc" not in d:
            raise ParameterError("SMC-PI gains need 'smc' (the B2 part)")
        d["smc"] = SMCGains.from_dict(d["smc"])
        return cls(**d)


class SMCPI(KernelController):
    """SMC with inverse Prandtl-Ishlinskii feedforward (baseline B3); controller protocol."""

    def __init__(self, gains: SMCPIGains):
        if not isinstance(gains, SMCPIGains):
            raise ParameterError(f"gains must be a SMCPIGains, got {type(gains).__name__}")
        self.gains = gains
        s0 = np.zeros(_N_STATE + gains.n_operators)   # play operators start at 0 (virgin state)
        s0[_UP] = gains.smc.u_safe
        super().__init__(KernelBundle(smc_pi_step, gains.pack(), s0, dict(MONITORS)),
                         1.0 / gains.fs)
