"""The linear baseline: a static gain (quasi-static) or a mass-spring-damper (full dynamics).

Quasi-static: y = G u(t - dead time) + offset, G [m per input unit] by least squares.
Full: m x'' + c x' + k x = g_u u, identified as k/m, c/m, g_u/m with m stated (default 0.15 kg),
simulated by the hfm kernel with every hysteresis coefficient zero. Both are returned as a
:class:`~piezostage.models.StageParams` (beta0 = beta1 = sigma1 = psi = 0), so the linear model can
also feed the controller design.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._validation import integer, real
from ..models.params import PARAM_UNITS, StageParams
from ._registry import register
from ._simulate import NOMINAL, simulate_full, stage_params_from_json, stage_row
from .analysis import band_limit
from .base import Estimator
from .delay import split_delay
from .model import IdentifiedModel
from .optimise import ParamSpec, optimise
from .problem import Problem, eq_signals

__all__ = ["LinearEstimator"]


@register
class LinearEstimator(Estimator):
    """Linear gain (quasi-static) or linear second-order model (full); see the module docstring.

    >>> LinearEstimator(dynamics="quasi-static").dynamics
    'quasi-static'

    ``substeps``: RK4 steps per sample of the full-dynamics simulation.
    """

    family = "linear"

    def __init__(self, *, m: float = 0.15, substeps: int = 10, dynamics: str = "auto", input_unit: str = "V",
                 output_unit: str = "m", max_dead_time: float | None = None, u_limits=None, seed: int = 0,
                 n_global: int = 8, n_starts: int = 2, max_nfev: int = 100,
                 max_samples: int = 100_000, creep: int = 0, creep_drive: str = "displacement",
                 progress=None):
        super().__init__(dynamics=dynamics, input_unit=input_unit, output_unit=output_unit,
                         max_dead_time=max_dead_time, u_limits=u_limits, seed=seed, n_global=n_global,
                         n_starts=n_starts, max_nfev=max_nfev, max_samples=max_samples, creep=creep,
                         creep_drive=creep_drive, progress=progress)
        self.m = m
        self.substeps = substeps

    def _fit(self, prob: Problem, dyn: str, max_d: int):
        m = real("m", self.m, positive=True)
        substeps = integer("substeps", self.substeps, low=1, high=1000)
        hold = self.hold_default[self.input_unit]
        if dyn == "quasi-static":
            best = None
            for d in range(0, max_d + 1):
                ui = prob.extract(prob.sim_input(d))
                w2 = prob.w2
                um = np.sum(w2 * ui) / w2.sum()
                tm = np.sum(w2 * prob.target) / w2.sum()
                den = float(np.sum(w2 * (ui - um) ** 2))
                G = float(np.sum(w2 * (ui - um) * (prob.target - tm)) / den) if den > 0 else 0.0
                r, off = prob.residual(G * prob.sim_input(d))
                c = float(r @ r)
                if best is None or c < best[0]:
                    best = (c, d, G, off)
            _, d, G, off = best
            k = m * NOMINAL.k / NOMINAL.m
            p = StageParams(m=m, k=k, b=NOMINAL.c / NOMINAL.m * m, T=G * k / 20.0, k_am=20.0, psi=(0.0, 0.0, 0.0),
                            sigma0=1.0, sigma1=0.0, beta0=0.0, beta1=0.0, beta2=0.0)
            note = {"statement": f"linear gain G = g_u/k [m/V] identified; m = {m:g} kg, k/m and c/m STATED (nominal "
                                 "set), not identified; no hysteresis"}
            info = {"fixed": note, "fitted_parameters": {"g_u/k": G}, "n_evaluations": max_d + 1}
        else:
            best = None
            for d in range(0, max_d + 1):
                u, ys, yd, ydd, _ = eq_signals(prob, d, zoh=hold == "zoh")
                A = np.column_stack((np.ones_like(ys), ydd, yd, ys))
                sc = np.max(np.abs(A), axis=0)
                sc[sc == 0] = 1.0
                coef, *_ = np.linalg.lstsq(A / sc, u, rcond=None)
                coef /= sc
                rr = float(np.mean((A @ coef - u) ** 2))
                if best is None or rr < best[0]:
                    best = (rr, d, coef)
            _, d0, coef = best
            fs = 1.0 / prob.dt
            a_m, a_c, a_k = coef[1:]
            if not (a_m > 0 and a_k > 0 and math.sqrt(a_k / a_m) / (2 * math.pi) < 0.5 * fs):
                G = float(np.ptp(prob.target) / max(np.ptp(prob.u), 1e-300))
                wn = 2 * math.pi * min(0.2 * fs, max(20 * band_limit(prob.u, prob.dt), 0.02 * fs))
                a_k = 1.0 / G
                a_m = a_k / wn ** 2
                a_c = 2 * 0.05 * wn * a_m
            km, cm, gm = a_k / a_m, max(a_c / a_m, 1e-3 * math.sqrt(a_k / a_m)), 1.0 / a_m
            wmax2 = (2.0 * substeps / prob.dt) ** 2
            specs = [ParamSpec("k/m", "1/s^2", km, km / 1e4, 0.5 * wmax2, log=True),
                     ParamSpec("c/m", "1/s", cm, 1e-6 * math.sqrt(km), 10 * math.sqrt(wmax2), log=True),
                     ParamSpec("g_u/m", "N/(V*kg)", gm, gm / 1e4, gm * 1e4, log=True)]

            def run(v, delay):
                p = StageParams(m=m, k=v[0] * m, b=v[1] * m, T=v[2] * m / 20.0, psi=(0.0, 0.0, 0.0), sigma1=0.0,
                                beta0=0.0, beta1=0.0, beta2=0.0)
                dd, f = split_delay(delay)
                uh = None if hold == "zoh" else prob.upsampled(delay, 2 * substeps, "fft" if prob.periodic else "sinc")
                return simulate_full(stage_row(p), prob.sim_input(dd), prob.dt, substeps, hold=hold, uh=uh, frac=f,
                                     u_before=prob.held_before(dd))

            vals, cost, info = self._run_optimiser(specs, lambda v: prob.residual(run(v, d0))[0])
            d = d0
            for dn in (d0 - 1, d0 + 1):
                if 0 <= dn <= max_d:
                    for s, v in zip(specs, vals):
                        s.value = float(v)
                    v2, c2, _ = optimise(specs, lambda v: prob.residual(run(v, dn))[0], seed=self.seed, n_global=0,
                                          n_starts=1, spread=3.0, max_nfev=self.max_nfev)
                    if c2 < cost:
                        vals, cost, d = v2, c2, dn
            if max_d > 0:  # continuous dead time, polished from the whole-sample optimum
                vals, d, cost, n_ref = self._refine_dead_time(specs, vals, cost,
                                                              lambda v: prob.residual(run(v[:3], v[3]))[0], d, max_d)
                info["dead_time_refine_evaluations"] = n_ref
            d = float(d)
            _, off = prob.residual(run(vals, d))
            p = StageParams(m=m, k=vals[0] * m, b=vals[1] * m, T=vals[2] * m / 20.0, psi=(0.0, 0.0, 0.0), sigma1=0.0,
                            beta0=0.0, beta1=0.0, beta2=0.0)
            info = {**info, "fixed": {"statement": f"m = {m:g} kg fixed (stated); k/m, c/m, g_u/m identified; no hysteresis"},
                    "fitted_parameters": {**dict(zip(("k/m", "c/m", "g_u/m"), map(float, vals))),
                                          "dead_time [samples]": d},
                    "dead_time_fit": "continuous (fractions of a sample): whole samples searched, then polished "
                                     "jointly" if max_d > 0 else "fixed at 0"}
        model = self._base_model(prob, dyn, hold=hold, substeps=substeps)
        p = p.replace(u_min=model.u_min if model.u_min is not None else -1e9,
                      u_max=model.u_max if model.u_max is not None else 1e9)
        return dataclasses.replace(model, params=p, dead_time=d * prob.dt, offset=off), info

    @classmethod
    def simulate_params(cls, model: IdentifiedModel, u, dt, *, x0=None, periodic=False, prob=None, d=0, frac=0.0,
                        u_before=None):
        p: StageParams = model.params
        u = np.ascontiguousarray(u, dtype=float)
        if model.dynamics == "quasi-static":
            return p.g_u / p.k * u
        substeps = max(model.substeps, int(math.ceil(math.sqrt(p.k / p.m) * dt / 1.5)))
        uh = None
        if model.hold != "zoh" and prob is not None:
            uh = prob.upsampled(d + frac, 2 * substeps, "fft" if prob.periodic else "sinc")
        x0f = None if x0 is None else np.array([x0[0], x0[1], 0.0])
        return simulate_full(stage_row(p), u, dt, substeps, hold=model.hold, periodic=periodic, uh=uh, x0=x0f,
                             frac=frac, u_before=u_before)

    @classmethod
    def state_names(cls, model):
        return () if model.dynamics == "quasi-static" else ("x_m", "v_m_per_s")

    @classmethod
    def params_to_json(cls, model):
        p = model.params
        d = {k: {"value": float(v), "unit": PARAM_UNITS[k]} for k, v in p.to_dict().items()}
        d["gain"] = {"value": p.g_u / p.k, "unit": f"m/{model.input_unit}", "note": "static gain g_u/k"}
        return d

    @classmethod
    def params_from_json(cls, d, proto):
        return stage_params_from_json(d)

    @classmethod
    def invariants(cls, model):
        p = model.params
        if model.dynamics == "quasi-static":
            return {"g_u/k": p.g_u / p.k}
        return {"k/m": p.k / p.m, "c/m": p.c / p.m, "g_u/m": p.g_u / p.m}
