"""Discrete PID with filtered derivative, optional model feedforward, optional notch on the
measurement and anti-windup (baseline B1).

    y <- N(y)                                   (optional notch, pre-warped Tustin biquad; off by default)
    e = r - y                                   (B1 uses the opposite sign of e = x - x_d inside)
    I_k = I_{k-1} + T_s e_k                     (conditional integration while saturated)
    D_k = (D_{k-1} + w_f (e_k - e_{k-1})) / (1 + w_f T_s)      (first-order filtered derivative)
    u_k = u_ff + K_P e_k + K_I I_k + K_D D_k,   u_ff = [m r'' + c r' + k r + Psi(r)] / g_u
    u_k <- clip(Gamma^-1[u_k], u_min, u_max)  (Gamma: the model's input-side plays, if any; identity otherwise)

Units: K_P [V/m], K_I [V/(m s)], K_D [V s/m], cut-off [Hz].
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .._validation import real
from ..errors import ParameterError
from ..models.hysteresis import check_input_play
from ..models.params import StageParams
from ._common import (IP_SIZE, MAX_INPUT_PLAY, biquad, clip, notch_coefficients, pack_input_play, play_forward,
                      play_inverse, ref_derivatives)
from .base import KernelBundle, KernelController, check_gain_fields
from .layout import Layout

__all__ = ["PIDGains", "PID"]

# packed parameters and state (binds _DT, ... here; the C enums P_*, S_*)
PARAMS = Layout(f"DT KP KI KD WF UMIN UMAX FF M C K P1 P3 P5 GU USAFE AW NOTCH NB:5 PLAY:{IP_SIZE}", c_prefix="P_",
                bind=globals())
STATE = Layout(f"I D EP UP SAT N R0:3 W:2 PF:{MAX_INPUT_PLAY}", c_prefix="S_", bind=globals())
_N_STATE = STATE.size
MONITORS = {"integral": _I}


@nb.njit(cache=True)
def pid_step(p, s, y, r, r_dot, r_ddot):
    dt = p[_DT]
    if not math.isfinite(y) or not math.isfinite(r):
        # safe action: hold the last output (u_safe before the first valid sample)
        return s[_UP]
    if p[_NOTCH] > 0.0:
        y = biquad(p, _NB, s, _W, y, s[_N] == 0.0)
    rd, rdd = ref_derivatives(s, _R0, r, r_dot, r_ddot, dt)
    e = r - y
    if s[_N] == 0.0:
        s[_EP] = e
    sat = s[_SAT]
    if not (p[_AW] > 0.0 and ((sat > 0.0 and e > 0.0) or (sat < 0.0 and e < 0.0))):
        s[_I] += dt * e
    wf = p[_WF]
    s[_D] = (s[_D] + wf * (e - s[_EP])) / (1.0 + wf * dt)
    s[_EP] = e
    u = p[_KP] * e + p[_KI] * s[_I] + p[_KD] * s[_D]
    if p[_FF] > 0.0:
        r2 = r * r
        psi = r * (p[_P1] + r2 * (p[_P3] + r2 * p[_P5]))
        u += (p[_M] * rdd + p[_C] * rd + p[_K] * r + psi) / p[_GU]
    u = play_inverse(p, _PLAY, s, _PF, u)  # the model's input-side plays (if any) compensated
    us = clip(u, p[_UMIN], p[_UMAX])
    s[_SAT] = 1.0 if u > p[_UMAX] else (-1.0 if u < p[_UMIN] else 0.0)
    s[_UP] = us
    play_forward(p, _PLAY, s, _PF, us)
    s[_N] += 1.0
    return us


@dataclass(frozen=True, slots=True, kw_only=True)
class PIDGains:
    """Gains of the discrete PID (B1). ``feedforward`` is the nominal model used for u_ff (None = off)."""

    fs: float
    """sampling rate [Hz]"""
    kp: float = 0.0
    """proportional gain [V/m]"""
    ki: float = 0.0
    """integral gain [V/(m s)]"""
    kd: float = 0.0
    """derivative gain [V s/m]"""
    derivative_cutoff: float = 3000.0
    """first-order derivative filter corner [Hz]"""
    feedforward: StageParams | None = None
    """nominal model for the feedforward u_ff (no hysteresis); None switches it off"""
    anti_windup: bool = True
    """conditional integration while the output is saturated"""
    u_min: float = 0.0
    """lowest output voltage [V]"""
    u_max: float = 7.5
    """highest output voltage [V]"""
    u_safe: float = 0.0
    """output held when the first measurement is non-finite [V]"""
    notch_freq: float = 0.0
    """notch on the measurement at this frequency [Hz] (0 = off; piezostage.analysis.notches_for designs it)"""
    notch_q: float = 2.0
    """quality factor of the notch's poles, 1 / (2 zeta_pole) [-]"""
    notch_zeta: float = 0.0
    """damping ratio of the notch's zeros [-]: 0 the ideal notch, a mode's damping the model-inverting one
    (above the poles' damping: an inverse notch)"""
    input_play: tuple = ()
    """the model's input-side play operators ((radius [V], weight [-]), ...), at most 8: the output
    (feedback + feedforward) passes through their analytic inverse, so the loop sees a linear
    actuator; () = none"""

    def __post_init__(self):
        object.__setattr__(self, "fs", real("fs", self.fs, low=1.0, high=1e6))
        object.__setattr__(self, "notch_freq", real("notch_freq", self.notch_freq, nonnegative=True))
        if self.notch_freq >= self.fs / 2:
            raise ParameterError(f"notch_freq must be below the Nyquist frequency {self.fs / 2:g} Hz, got {self.notch_freq!r}")
        object.__setattr__(self, "notch_q", real("notch_q", self.notch_q, positive=True))
        object.__setattr__(self, "notch_zeta", real("notch_zeta", self.notch_zeta, nonnegative=True))
        for name in ("kp", "ki", "kd"):
            object.__setattr__(self, name, real(name, getattr(self, name)))
        object.__setattr__(self, "derivative_cutoff", real("derivative_cutoff", self.derivative_cutoff, positive=True))
        if self.feedforward is not None and not isinstance(self.feedforward, StageParams):
            raise ParameterError(f"feedforward must be a StageParams or None, got {type(self.feedforward).__name__}")
        lo, hi = real("u_min", self.u_min), real("u_max", self.u_max)
        if hi <= lo:
            raise ParameterError(f"u_max must be > u_min, got u_min={lo}, u_max={hi}")
        object.__setattr__(self, "u_safe", real("u_safe", self.u_safe, low=lo, high=hi))
        object.__setattr__(self, "input_play", check_input_play(self.input_play))
        pack_input_play(self.input_play)  # the count and distinct radii the kernel needs

    def pack(self) -> np.ndarray:
        p = np.zeros(PARAMS.size)
        p[_DT] = 1.0 / self.fs
        p[_KP], p[_KI], p[_KD] = self.kp, self.ki, self.kd
        p[_WF] = 2 * math.pi * self.derivative_cutoff
        p[_UMIN], p[_UMAX] = self.u_min, self.u_max
        ff = self.feedforward
        if ff is not None:
            p[_FF] = 1.0
            p[_M], p[_C], p[_K] = ff.m, ff.c, ff.k
            p[_P1], p[_P3], p[_P5] = ff.psi
            p[_GU] = ff.g_u
        else:
            p[_GU] = 1.0
        p[_USAFE] = self.u_safe
        p[_AW] = 1.0 if self.anti_windup else 0.0
        if self.notch_freq > 0:
            p[_NOTCH] = 1.0
            p[_NB:_NB + 5] = notch_coefficients(self.notch_freq, self.notch_zeta, 0.5 / self.notch_q, self.fs)
        p[_PLAY:_PLAY + IP_SIZE] = pack_input_play(self.input_play)
        return p

    def to_dict(self) -> dict:
        """JSON-ready dict (SI units; the feedforward model as :meth:`StageParams.to_dict` or None)"""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["feedforward"] = None if self.feedforward is None else self.feedforward.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "PIDGains":
        """inverse of :meth:`to_dict`; unknown keys are an error

        ``d``: the dict of :meth:`to_dict`.
        """
        d = dict(d)
        check_gain_fields(cls, d, "PID")
        ff = d.get("feedforward")
        if ff is not None:
            d["feedforward"] = ff if isinstance(ff, StageParams) else StageParams.from_dict(ff)
        return cls(**d)


class PID(KernelController):
    """Discrete PID controller (see module docstring); implements the controller protocol."""

    def __init__(self, gains: PIDGains):
        if not isinstance(gains, PIDGains):
            raise ParameterError(f"gains must be a PIDGains, got {type(gains).__name__}")
        self.gains = gains
        s0 = np.zeros(_N_STATE)
        s0[_UP] = gains.u_safe
        s0[_PF:_PF + MAX_INPUT_PLAY] = gains.u_safe  # the plays at rest on the held output
        super().__init__(KernelBundle(pid_step, gains.pack(), s0, dict(MONITORS)), 1.0 / gains.fs)
