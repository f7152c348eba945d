"""The baselines' design by simulation (METHOD §5 B3): the 1 Hz open-loop record the SMC + inverse-PI
design fits its inverse operator to, made on the design model by the simulator.

:func:`design_smc_pi` (``ps.design_smc_pi``) is :func:`piezostage.controllers.baselines.design_smc_pi` (the
fit to a given record) with the record made by :func:`pi_record` when none is given; the same record is the
family's ``plant_inputs`` in the study (measured on the study's plant before the design, as on the bench).
B1 and B2 are rule designs (linearised margins, METHOD's rules) and stay in :mod:`piezostage.controllers`.
"""

from __future__ import annotations

import numpy as np

from .._validation import real
from ..controllers import baselines
from ..controllers.baselines import design_plant, span_of
from ..controllers.design import FS_DESIGN_RANGE
from ..controllers.smc import SMCPIGains
from ..errors import DesignError
from ..models.twin import Stage
from ..signals.base import Signal
from ..simulation import simulate
from .designs import provide

__all__ = ["design_smc_pi", "pi_record", "smc_pi_record"]


def pi_record(model, *, fs: float, span=(10e-6, 40e-6), axis: str = "x", frequency: float = 1.0,
              periods: float = 2.0, seed: int = 0):
    """A 1 Hz open-loop record (u [V], y [m], dt [s]) whose displacement spans ``span`` [m].

    The voltage is a raised cosine u_c - (du/2) cos(2 pi f t) after a half-period ramp from 0 V, run
    on the Stage itself (when the design model is a Stage: the open-loop experiment) or on the
    nominal model (otherwise); u_c and du are corrected twice from the measured range.

    ``model``: StageParams, Stage or identified model (its ``axis``); ``fs`` [Hz] the sampling rate;
    ``frequency`` [Hz] of the cosine, ``periods`` of it after the ramp; ``seed`` the sensor noise.
    """
    fs = real("fs", fs, low=FS_DESIGN_RANGE[0], high=FS_DESIGN_RANGE[1])
    dp = design_plant(model, fs=fs, axis=axis)
    x_lo, x_hi = span_of(span)
    p = dp.params
    plant = dp.stage if isinstance(dp.stage, Stage) else p
    f = real("frequency", frequency, positive=True)
    T_ramp = 0.5 / f
    duration = T_ramp + real("periods", periods, positive=True) / f

    class _Excitation(Signal):
        unit = "V"

        def __init__(self, lo, hi):
            self.lo, self.hi = lo, hi

        def evaluate(self, t):
            t = np.asarray(t, dtype=float)
            ramp = np.clip(t / T_ramp, 0.0, 1.0)
            ramp = ramp * ramp * (3 - 2 * ramp)
            c, a = 0.5 * (self.lo + self.hi), 0.5 * (self.hi - self.lo)
            tc = np.maximum(t - T_ramp, 0.0)
            u = np.where(t < T_ramp, self.lo * ramp, c - a * np.cos(2 * np.pi * f * tc))
            return u, np.zeros_like(t), np.zeros_like(t)

    k_eff = p.k + 0.5 * p.beta0 * p.sigma0
    static = lambda x: (k_eff * x + float(p.Psi(x))) / p.g_u  # noqa: E731
    lo, hi = static(x_lo), static(x_hi)
    n_tail = int(round(fs / f))      # the last period
    for it in range(3):
        lo_c = min(max(lo, p.u_min), p.u_max)
        hi_c = min(max(hi, p.u_min), p.u_max)
        res = simulate(plant, excitation=_Excitation(lo_c, hi_c), duration=duration, fs=fs, axis=axis, seed=seed)
        x = res.y[-n_tail:, 0]
        m_lo, m_hi = float(x.min()), float(x.max())
        if it == 2:
            break
        gain = (m_hi - m_lo) / max(hi_c - lo_c, 1e-9)
        if not gain > 0:
            raise DesignError("the open-loop record for the inverse-PI identification does not move the stage")
        lo = lo_c + (x_lo - m_lo) / gain
        hi = hi_c + (x_hi - m_hi) / gain
    return np.array(res.u[:, 0]), np.array(res.y[:, 0]), 1.0 / fs


def design_smc_pi(model, *, fs: float = 20000.0, span=(10e-6, 40e-6), record=None, n_operators: int = 10,
                  bandwidth: float | None = None, gain_factor: float = 0.3, axis: str = "x") -> SMCPIGains:
    """B3: B2 with K = ``gain_factor`` x 320 m/s^2 (0.3 by default) and the direct inverse PI operator
    (:func:`piezostage.controllers.baselines.design_smc_pi`), fitted to the 1 Hz open-loop ``record =
    (u [V], y [m], dt [s])`` spanning ``span`` [m]. Without a record one is made by :func:`pi_record`
    (simulating the Stage itself, or the nominal model).

    ``fs`` [Hz]; ``n_operators``: play operators of the inverse; ``bandwidth`` [Hz] of the surface
    (as B2); ``axis`` of a Stage model.
    """
    if record is None:
        dp = design_plant(model, fs=fs, axis=axis)
        record = pi_record(dp, fs=fs, span=span_of(span))
        model = dp
    return baselines.design_smc_pi(model, record=record, fs=fs, span=span, n_operators=n_operators,
                                   bandwidth=bandwidth, gain_factor=gain_factor, axis=axis)


def smc_pi_record(plant, *, fs, span, seed) -> dict:
    """the smc-pi family's ``plant_inputs``: ``{"record": pi_record(plant, ...)}``"""
    return {"record": pi_record(plant, fs=fs, span=span, seed=seed)}


provide("smc-pi", design=design_smc_pi, plant_inputs=smc_pi_record)
