"""The Bouc-Wen oscillator (Noel-Schoukens benchmark form), identified from input/displacement.

    m y'' + c y' + k y + z = g u,   z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)

With a force input (``input_unit="N"``) the input gain g is 1 and beta, gamma, delta appear only
as beta*gamma and beta*delta: beta = 1 is fixed (issue #3) and the estimator fits m [kg], c
[N*s/m], k [N/m], alpha [N/m], gamma = beta*gamma [1/m], delta = beta*delta [1/m] (nu = 1 fixed
unless ``nu=None``). With a voltage input one common factor on m, c, k, alpha, z and g is free, so
m is fixed at a stated value (``m``, default 1 kg) and g [N/V] is fitted.

Quasi-static records identify only y + z/k = (g/k) u with z driven by the path of y: G = g/k
[m/V], A = alpha/k [-], gamma, delta [1/m]; then k = 1 N/m is stated, and m, c are placeholders.

Simulation reuses the hysteresis package: ``bw_oscillator`` (RK4, the benchmark's 20x
upsampling by default, band-limited input interpolation) for full dynamics, the exact
rate-independent increment ``bw_increment_nu1`` for the quasi-static map.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._validation import integer, real
from ..errors import ParameterError
from ..models.hysteresis import BoucWenOscillatorParams
from ..models.hysteresis._kernels import bw_oscillator, bw_simulate
from . import _kernels as K
from ._registry import register
from ._simulate import simulate_qs
from .base import Estimator
from .model import IdentifiedModel
from .optimise import ParamSpec, optimise
from .problem import Problem, eq_signals, path_repeat
from .upsample import fine_input

__all__ = ["BoucWenEstimator"]

_UNITS = {"m_L": "kg", "c_L": "N*s/m", "k_L": "N/m", "alpha": "N/m", "beta": "1/m (nu = 1)", "gamma": "-",
          "delta": "-", "nu": "-"}


def _zeta(y, gamma, delta, nu, periodic):
    path, sl = path_repeat(y, periodic)
    z = np.empty_like(path)
    bw_simulate(path, path[0], 0.0, 1.0, 1.0, gamma, delta, nu, 4, z)
    return z[sl]


def _grid(span):
    g = np.logspace(math.log10(0.05 / span), math.log10(30.0 / span), 10)
    rho = np.linspace(-1.8, 0.9, 10)
    for gi in g:
        for r in rho:
            yield gi, gi * r


@register
class BoucWenEstimator(Estimator):
    """Identify a Bouc-Wen oscillator (full dynamics) or its quasi-static map; see the module doc.

    Options beyond the base class: ``m`` stated mass [kg] for voltage inputs (default 1 kg),
    ``nu`` fixed exponent (default 1; None fits it), ``upsample`` RK4 steps per sample (default 20,
    as the benchmark).

    >>> BoucWenEstimator(input_unit="N").nu
    1.0
    """

    family = "bouc-wen"
    hold_default = {"V": "smooth", "N": "smooth"}

    def __init__(self, *, m: float = 1.0, nu: float | None = 1.0, upsample: int = 20, dynamics: str = "auto",
                 input_unit: str = "V", output_unit: str = "m", max_dead_time: float | None = None, u_limits=None,
                 seed: int = 0, n_global: int = 24, n_starts: int = 3, max_nfev: int = 200,
                 max_samples: int = 100_000, creep: int = 0, creep_drive: str = "displacement",
                 progress=None):
        super().__init__(dynamics=dynamics, input_unit=input_unit, output_unit=output_unit,
                         max_dead_time=max_dead_time, u_limits=u_limits, seed=seed, n_global=n_global,
                         n_starts=n_starts, max_nfev=max_nfev, max_samples=max_samples, creep=creep,
                         creep_drive=creep_drive, progress=progress)
        self.m = m
        self.nu = nu
        self.upsample = upsample

    def _fit(self, prob: Problem, dyn: str, max_d: int):
        m_fixed = real("m", self.m, positive=True)
        nu0 = 1.0 if self.nu is None else real("nu", self.nu, low=1.0)
        up = integer("upsample", self.upsample, low=1, high=1000)
        force = self.input_unit == "N"
        self._report(0.02, "initial guess (equation error)")
        span = float(np.std(prob.target)) * 2.0 or 1e-9
        if dyn == "quasi-static":
            best = None
            for d in range(0, max_d + 1):
                u, ys, _, _, per = eq_signals(prob, d)
                x = ys - ys.mean()
                for g, dl in _grid(span):
                    zt = _zeta(x, g, dl, nu0, per)
                    A = np.column_stack((np.ones_like(x), x, zt))
                    coef, *_ = np.linalg.lstsq(A, u, rcond=None)
                    if coef[1] <= 0 or coef[2] <= 0:
                        continue
                    r = float(np.mean((A @ coef - u) ** 2))
                    if best is None or r < best[0]:
                        best = (r, d, np.array([1.0 / coef[1], coef[2] / coef[1], g, dl]))
            if best is None:
                G = float(np.ptp(prob.target) / max(np.ptp(prob.u), 1e-300))
                best = (0.0, 0, np.array([G, 0.3, 1.0 / span, 0.0]))
            _, d0, v0 = best
            specs = [ParamSpec("G", "m/V", v0[0], v0[0] / 1e3, v0[0] * 1e3, log=True),
                     ParamSpec("A", "-", max(v0[1], 1e-4), 1e-6, 1e3, log=True),
                     ParamSpec("gamma", "1/m", v0[2], -200 / span, 200 / span, scale=1.0 / span),
                     ParamSpec("delta", "1/m", v0[3], -200 / span, 200 / span, scale=1.0 / span)]
            if self.nu is None:
                specs.append(ParamSpec("nu", "-", 1.0, 1.0, 4.0, scale=1.0))

            def run(v, d):
                nu = v[4] if self.nu is None else nu0
                q = np.array([v[0], 0.0, 1.0, v[1], v[2], v[3], nu])
                return simulate_qs(q, prob.sim_input(d), kind=K.QS_BW)
        else:
            best = None
            for d in range(0, max_d + 1):
                u, ys, yd, ydd, per = eq_signals(prob, d)
                for g, dl in _grid(span):
                    zt = _zeta(ys, g, dl, nu0, per)
                    A = np.column_stack((np.ones_like(ys), ydd, yd, ys, zt))
                    sc = np.max(np.abs(A), axis=0)
                    sc[sc == 0] = 1.0
                    coef, *_ = np.linalg.lstsq(A / sc, u, rcond=None)
                    coef = coef / sc
                    if coef[1] <= 0 or coef[4] <= 0:
                        continue
                    r = float(np.mean((A @ coef - u) ** 2))
                    if best is None or r < best[0]:
                        best = (r, d, coef, g, dl)
            if best is None:
                raise ParameterError("no Bouc-Wen initial guess: the equation-error fit found no positive mass")
            _, d0, coef, g, dl = best
            gain = 1.0 if force else m_fixed / coef[1]
            mm, cc, kk, al = (coef[1:5] * gain)
            specs = [] if not force else [ParamSpec("m_L", "kg", mm, mm / 100, mm * 100, log=True)]
            if not force:
                specs.append(ParamSpec("g", "N/V", gain, gain / 1e4, gain * 1e4, log=True))
            wn = math.sqrt(max(kk + al, 1e-12) / (mm if force else m_fixed))
            specs += [ParamSpec("c_L", "N*s/m", max(cc, 1e-4 * wn * mm), 0.0, math.inf,
                                scale=max(abs(cc), 1e-3 * wn * mm)),
                      ParamSpec("k_L", "N/m", kk, -math.inf, math.inf, scale=max(abs(kk), 0.1 * abs(al))),
                      ParamSpec("alpha", "N/m", max(al, 1e-6 * abs(kk)), 1e-9, math.inf, log=True),
                      ParamSpec("gamma", "1/m", g, -200 / span, 200 / span, scale=1.0 / span),
                      ParamSpec("delta", "1/m", dl, -200 / span, 200 / span, scale=1.0 / span)]
            if self.nu is None:
                specs.append(ParamSpec("nu", "-", 1.0, 1.0, 4.0, scale=1.0))
            h = prob.dt / up

            def run(v, delay):
                # ``delay`` in samples, fractions allowed (the smooth input delayed on the fine grid)
                p, gain_ = _pack(v, force, m_fixed, nu0, self.nu is None)
                uh = prob.upsampled(delay, 2 * up, "fft" if prob.periodic else "sinc")
                out = np.empty((prob.sim_input(0).size, 3))
                bw_oscillator(p, uh * gain_ if gain_ != 1.0 else uh, h, up, np.zeros(3), out)
                return out[:, 0]

        vals, cost, info = self._run_optimiser(specs, lambda v: prob.residual(run(v, d0))[0])
        d = d0
        for dn in (d0 - 1, d0 + 1):
            if 0 <= dn <= max_d:
                for s, v in zip(specs, vals):
                    s.value = float(v)
                v2, c2, _ = optimise(specs, lambda v: prob.residual(run(v, dn))[0], seed=self.seed, n_global=0,
                                      n_starts=1, spread=3.0, max_nfev=max(20, self.max_nfev // 4))
                if c2 < cost * (1 - 1e-9):
                    vals, cost, d = v2, c2, dn
        if dyn == "full" and max_d > 0:
            # continuous dead time, polished with the other parameters from the whole-sample optimum
            n_par = len(specs)
            vals, d, cost, n_ref = self._refine_dead_time(specs, vals, cost,
                                                          lambda v: prob.residual(run(v[:n_par], v[n_par]))[0], d,
                                                          max_d)
            info["dead_time_refine_evaluations"] = n_ref
            info["dead_time_fit"] = "continuous (fractions of a sample): whole samples searched, then polished jointly"
        else:
            info["dead_time_fit"] = "whole samples" if dyn == "quasi-static" else "fixed at 0"
        _, off = prob.residual(run(vals, d))
        if dyn == "quasi-static":
            G, A, g, dl = vals[:4]
            nu = vals[4] if self.nu is None else nu0
            params = BoucWenOscillatorParams(m_L=1e-12, c_L=0.0, k_L=1.0, alpha=A, beta=1.0, gamma=g, delta=dl, nu=nu)
            gain = G
            note = {"beta": 1.0, "k_L_N_per_m": 1.0,
                    "statement": "quasi-static record: only G = g/k [m/V], A = alpha/k, beta*gamma, beta*delta are "
                                 "identified; beta = 1 and k = 1 N/m are stated, m and c are placeholders"}
        else:
            p, gain = _pack(vals, force, m_fixed, nu0, self.nu is None)
            params = BoucWenOscillatorParams(m_L=p[0], c_L=p[1], k_L=p[2], alpha=p[3], beta=1.0, gamma=p[5],
                                             delta=p[6], nu=p[7])
            note = {"beta": 1.0, **({"input_gain": 1.0} if force else {"m_kg": m_fixed}),
                    "statement": "beta = 1 fixed (only beta*gamma and beta*delta are identifiable; issue #3); "
                                 + ("force input: gain 1" if force else f"voltage input: m = {m_fixed:g} kg stated, "
                                    "input gain g [N/V] fitted")}
        model = self._base_model(prob, dyn, hold="smooth", substeps=up, input_gain=float(gain))
        info = {**info, "fixed": note, "fitted_parameters": dict(zip([s.name for s in specs], map(float, vals)))}
        return dataclasses.replace(model, params=params, dead_time=d * prob.dt, offset=off), info

    @classmethod
    def simulate_params(cls, model: IdentifiedModel, u, dt, *, x0=None, periodic=False, prob=None, d=0, frac=0.0,
                        u_before=None):
        p: BoucWenOscillatorParams = model.params
        u = np.ascontiguousarray(u, dtype=float)
        if model.dynamics == "quasi-static":
            q = np.array([model.input_gain / p.k_L, 0.0, 1.0, p.alpha / p.k_L, p.beta * p.gamma, p.beta * p.delta, p.nu])
            xs = None if x0 is None else (x0[0], x0[1] / p.k_L)
            return simulate_qs(q, u, kind=K.QS_BW, x0=xs)
        up = model.substeps
        if prob is not None:
            uh = prob.upsampled(d + frac, 2 * up, "fft" if prob.periodic else "sinc")
        else:
            uh = fine_input(u, 2 * up, periodic=periodic, frac=frac)
        out = np.empty((u.size, 3))
        bw_oscillator(p.pack(), uh * model.input_gain, dt / up, up,
                      np.zeros(3) if x0 is None else np.asarray(x0, dtype=float), out)
        return out[:, 0]

    @classmethod
    def state_names(cls, model):
        if model.dynamics == "quasi-static":
            return ("y_m", "z_N")
        return ("y_m", "v_m_per_s", "z_N")

    @classmethod
    def params_to_json(cls, model):
        p = model.params
        d = {k: {"value": float(getattr(p, k)), "unit": u} for k, u in _UNITS.items()}
        d["input_gain"] = {"value": model.input_gain, "unit": f"N/{model.input_unit}"}
        return d

    @classmethod
    def params_from_json(cls, d, proto):
        return BoucWenOscillatorParams(**{k: float(d[k]["value"]) for k in _UNITS})

    @classmethod
    def invariants(cls, model):
        p = model.params
        if model.dynamics == "quasi-static":
            return {"G=g/k": model.input_gain / p.k_L, "alpha/k": p.alpha / p.k_L, "beta*gamma": p.beta * p.gamma,
                    "beta*delta": p.beta * p.delta, "nu": p.nu}
        g = model.input_gain
        return {"m/g": p.m_L / g, "c/g": p.c_L / g, "k/g": p.k_L / g, "alpha/g": p.alpha / g,
                "beta*gamma": p.beta * p.gamma, "beta*delta": p.beta * p.delta, "nu": p.nu}


def _pack(v, force, m_fixed, nu0, fit_nu):
    """packed oscillator row (m, c, k, alpha, beta=1, gamma, delta, nu) and the input gain"""
    if force:
        mm, cc, kk, al, g, dl = v[:6]
        gain = 1.0
        nu = v[6] if fit_nu else nu0
    else:
        gain, cc, kk, al, g, dl = v[:6]
        mm = m_fixed
        nu = v[6] if fit_nu else nu0
    return np.array([mm, cc, kk, al, 1.0, g, dl, nu]), gain
