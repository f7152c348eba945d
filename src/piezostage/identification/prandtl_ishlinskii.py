"""Prandtl-Ishlinskii (PI) hysteresis identified from input/displacement (quasi-static only).

    y = p0 u + sum_i p_i F_{r_i}[u] + offset,    p0, p_i >= 0 (invertible operator)

The play operators and the least-squares pieces come from
:mod:`piezostage.models.hysteresis.prandtl_ishlinskii` (``play_outputs``, ``default_thresholds``).
For given thresholds the weights and the offset are a bounded *linear* least-squares problem
(global optimum); the estimator then refines the thresholds r_i (> 0, increasing) by bounded
nonlinear least squares with the weights projected out at every step, starting from the uniform
thresholds of the hysteresis package and from a few perturbed sets (multi-start, seeded). The
dead time (integer samples) is selected by the smallest residual.

Rate-independent: ``dynamics="full"`` is refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._validation import integer
from ..models.hysteresis import PrandtlIshlinskii, default_thresholds, play_outputs
from ._registry import register
from .base import Estimator
from .model import IdentifiedModel
from .problem import Problem

__all__ = ["PrandtlIshlinskiiEstimator"]


def _design(prob: Problem, d: int, r: np.ndarray) -> np.ndarray:
    """columns [u, F_r1[u], ...] on the problem's comparison window"""
    ui = prob.sim_input(d)
    F = play_outputs(ui, r)
    return np.column_stack((prob.extract(ui), prob.extract(F) if F.ndim == 2 else prob.extract(F)))


def _weights(prob: Problem, A: np.ndarray):
    """nonnegative weights, free offset: weighted bounded least squares; returns (coef, offset, residual)"""
    from scipy.optimize import lsq_linear

    w = prob.weights
    t = prob.target
    wm = np.sum(prob.w2 * t) / prob.w2.sum()
    Am = (prob.w2 @ A) / prob.w2.sum()
    Ac = (A - Am) * w[:, None]
    tc = (t - wm) * w
    sc = np.max(np.abs(Ac), axis=0)
    sc[sc == 0] = 1.0
    res = lsq_linear(Ac / sc, tc, bounds=(0.0, np.inf), method="bvls", tol=1e-12)
    coef = res.x / sc
    off = float(wm - Am @ coef)
    r = Ac @ coef - tc
    return coef, off, r


@register
class PrandtlIshlinskiiEstimator(Estimator):
    """Identify a Prandtl-Ishlinskii operator u [V] -> y [m] with ``n_operators`` play operators.

    ``optimize_thresholds`` (default True) refines the thresholds by nonlinear least squares.

    >>> PrandtlIshlinskiiEstimator(n_operators=16).n_operators
    16
    """

    family = "prandtl-ishlinskii"
    supports_full = False

    def __init__(self, *, n_operators: int = 16, optimize_thresholds: bool = True, dynamics: str = "auto",
                 input_unit: str = "V", output_unit: str = "m", max_dead_time: float | None = None, u_limits=None,
                 seed: int = 0, n_global: int = 8, n_starts: int = 2, max_nfev: int = 60,
                 max_samples: int = 100_000, creep: int = 0, creep_drive: str = "displacement",
                 progress=None):
        super().__init__(dynamics=dynamics, input_unit=input_unit, output_unit=output_unit,
                         max_dead_time=max_dead_time, u_limits=u_limits, seed=seed, n_global=n_global,
                         n_starts=n_starts, max_nfev=max_nfev, max_samples=max_samples, creep=creep,
                         creep_drive=creep_drive, progress=progress)
        self.n_operators = n_operators
        self.optimize_thresholds = optimize_thresholds

    def _fit(self, prob: Problem, dyn: str, max_d: int):
        from scipy.optimize import least_squares

        n = integer("n_operators", self.n_operators, low=1, high=200)
        r0 = default_thresholds(prob.u, n + 1)[1:]  # r = 0 duplicates the linear term
        span = float(np.ptp(prob.u))
        best = None
        for d in range(0, max_d + 1):
            coef, off, res = _weights(prob, _design(prob, d, r0))
            c = float(res @ res)
            if best is None or c < best[0]:
                best = (c, d, r0, coef, off)
        cost, d, r, coef, off = best
        info = {"n_evaluations": max_d + 1, "thresholds": "uniform (hysteresis package default)"}
        if self.optimize_thresholds and n > 1:
            self._report(0.1, "threshold refinement")
            # parameterise increasing thresholds by positive log-increments
            def to_r(q):
                return np.cumsum(np.exp(q)) * span

            def fun(q):
                _, _, res = _weights(prob, _design(prob, d, to_r(q)))
                return res

            inc = np.diff(np.concatenate(([0.0], r0))) / span
            rng = np.random.default_rng(self.seed)
            starts = [np.log(inc)] + [np.log(inc) + rng.normal(0, 0.5, n) for _ in range(max(0, self.n_starts - 1))]
            bestq, bestc = None, cost
            nfev = 0
            for i, q0 in enumerate(starts):
                sol = least_squares(fun, q0, bounds=(np.log(1e-4), np.log(1.0)), method="trf", x_scale=1.0,
                                    max_nfev=self.max_nfev, diff_step=1e-4)
                nfev += sol.nfev
                if 2 * sol.cost < bestc:
                    bestq, bestc = sol.x, 2 * sol.cost
                self._report(0.1 + 0.8 * (i + 1) / len(starts), "threshold refinement")
            if bestq is not None and np.all(np.diff(to_r(bestq)) > 0):
                r = to_r(bestq)
                coef, off, _ = _weights(prob, _design(prob, d, r))
                info["thresholds"] = "refined by bounded nonlinear least squares (multi-start)"
            info["n_evaluations"] = int(info["n_evaluations"] + nfev)
        pi = PrandtlIshlinskii.from_arrays(float(coef[0]), coef[1:], r)
        model = self._base_model(prob, "quasi-static", hold="zoh", substeps=1)
        info["fixed"] = {"statement": f"{n} play operators with nonnegative weights; thresholds in {self.input_unit}"}
        return dataclasses.replace(model, params=pi, dead_time=d * prob.dt, offset=off), info

    @classmethod
    def simulate_params(cls, model: IdentifiedModel, u, dt, *, x0=None, periodic=False, prob=None, d=0, frac=0.0,
                        u_before=None):
        pi: PrandtlIshlinskii = model.params
        return pi.simulate(np.ascontiguousarray(u, dtype=float), state=x0)

    @classmethod
    def state_names(cls, model):
        return tuple(f"play{i}_{model.input_unit}" for i in range(model.params.params.n_operators))

    @classmethod
    def params_to_json(cls, model):
        p = model.params.params
        u = model.input_unit
        return {"p0": {"value": p.p0, "unit": f"m/{u}"},
                "weights": {"value": list(p.weights), "unit": f"m/{u}"},
                "thresholds": {"value": list(p.thresholds), "unit": u}}

    @classmethod
    def params_from_json(cls, d, proto):
        return PrandtlIshlinskii.from_arrays(float(d["p0"]["value"]), [float(v) for v in d["weights"]["value"]],
                                             [float(v) for v in d["thresholds"]["value"]])

    @classmethod
    def invariants(cls, model):
        p = model.params.params
        return {"p0": p.p0, "sum_weights": float(sum(p.weights)), "n_operators": p.n_operators}
