"""Prandtl-Ishlinskii (PI) hysteresis identified from input/displacement (quasi-static only).

    y = p0 u + sum_i p_i F_{r_i}[u] + offset,    p0, p_i >= 0 (invertible operator)

The play operators and the least-squares pieces come from
:mod:`piezostage.models.hysteresis.prandtl_ishlinskii` (``play_outputs``, ``default_thresholds``).
For given thresholds the weights and the offset are a bounded *linear* least-squares problem
(global optimum); the estimator then refines the thresholds r_i (> 0, increasing) by bounded
nonlinear least squares with the weights projected out at every step, starting from the uniform
thresholds of the hysteresis package and from a few perturbed sets (multi-start, seeded). The
dead time (integer samples) is selected by the smallest residual.

Rate-independent by default: ``dynamics="full"`` is refused.

``rate_dependent=True``: a rate-dependent Prandtl-Ishlinskii operator (the family of Ang et al.
2007 and Al Janaideh, Rakheja & Su 2009) whose play radii grow with the input's rate,

    R_i(t) = r_i (1 + c |du/dt|),      c >= 0 [s / input unit],

(du/dt the backward difference of the held samples), so the loop widens when the input moves
faster, as a piezo stack's does (its dielectric and viscous losses). c (``rate_time``, the time
over which the input moves by one unit at which the radii double) is one more nonlinear parameter:
searched on a grid with the dead time, then refined by a bounded scalar search; c = 0 is the
rate-independent operator. It is
identifiable only from a record that spans more than one rate (:func:`spans_rates`): on a record at
one rate a wider loop is the same as larger thresholds. The model then holds a
:class:`RateDependentPI` and its MODEL.json a ``rate_time`` parameter [s].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .._validation import integer
from ..errors import ParameterError
from ..models.hysteresis import PrandtlIshlinskii, default_thresholds, play_outputs
from ._registry import register
from .base import Estimator
from .model import IdentifiedModel
from .problem import Problem

__all__ = ["PrandtlIshlinskiiEstimator", "RateDependentPI", "rate_play_outputs", "spans_rates"]

#: the grid of c |du/dt|max (the radii's growth at the record's fastest rate) of the initial search
RATE_GRID = (0.0, 0.03, 0.1, 0.3, 1.0, 3.0)
#: a record spans more than one rate when its half-cycles' durations differ by more than this factor
RATE_SPAN = 2.0


def rate_play_outputs(u, thresholds, c: float, dt: float, *, states=None, u_before=None) -> np.ndarray:
    """rate-dependent play outputs (len(u), n) [input unit]: radii ``thresholds`` (1 + ``c`` |du/dt|)
    (``c`` [s / input unit], ``dt`` [s]); from ``states`` (default zeros) with ``u_before`` held before u[0]
    (default u[0]: at rest)"""
    from ._kernels import rate_play_matrix

    u = np.ascontiguousarray(u, dtype=float)
    r = np.ascontiguousarray(thresholds, dtype=float)
    st = np.zeros(r.size) if states is None else np.array(states, dtype=float)
    out = np.empty((u.size, r.size))
    rate_play_matrix(r, float(c), st, u, float(u[0] if u_before is None else u_before), float(dt), out)
    return out


@dataclass(frozen=True, slots=True)
class RateDependentPI:
    """A Prandtl-Ishlinskii operator whose play radii grow with the input's rate:
    R_i = r_i (1 + ``rate_time`` |du/dt|) (``pi``: the weights, thresholds and linear term).

    >>> from piezostage.models.hysteresis import PrandtlIshlinskii
    >>> m = RateDependentPI(PrandtlIshlinskii.from_arrays(1.0, (0.5,), (1.0,)), 0.0)
    >>> m.simulate([2.0, 0.0, 2.0], 1e-3).tolist()   # rate_time 0: the rate-independent operator
    [2.5, 0.5, 2.5]
    """

    pi: PrandtlIshlinskii
    """the operator at rest (zero rate)"""
    rate_time: float
    """c [s / input unit]: the radii's relative growth per unit input rate (input unit per s)"""

    def __post_init__(self):
        if not isinstance(self.pi, PrandtlIshlinskii):
            raise TypeError(f"pi must be a PrandtlIshlinskii, got {type(self.pi).__name__}")
        b = float(self.rate_time)
        if not (np.isfinite(b) and b >= 0):
            raise ParameterError(f"rate_time must be a finite number >= 0 [s per input unit], got {self.rate_time!r}")
        object.__setattr__(self, "rate_time", b)

    @property
    def params(self):
        """the operator's weights and thresholds (:class:`~piezostage.models.hysteresis.PIParams`)"""
        return self.pi.params

    def simulate(self, u, dt: float, *, state=None) -> np.ndarray:
        """output [output unit] after each sample of ``u`` [input unit] sampled every ``dt`` [s],
        from the play states ``state`` (default the operator's own), at rest before u[0]"""
        p0, w, r = self.pi.params.arrays()
        F = rate_play_outputs(u, r, self.rate_time, dt, states=self.pi.init_state() if state is None else state)
        return p0 * np.asarray(u, dtype=float) + F @ w


def _half_cycles(u) -> np.ndarray:
    """lengths [samples] of the input's half-cycles between reversals larger than a tenth of its span"""
    u = np.asarray(u, dtype=float)
    band = 0.1 * float(np.ptp(u))
    if not band > 0:
        return np.zeros(0)
    turns, s = [], 0
    hi = lo = u[0]
    k_hi = k_lo = 0
    for k, v in enumerate(u):  # reversals by more than `band` (noise and minor wiggles ignored)
        if v > hi:
            hi, k_hi = v, k
        if v < lo:
            lo, k_lo = v, k
        if s >= 0 and hi - v > band:
            turns.append(k_hi)
            s, lo, k_lo = -1, v, k
        elif s <= 0 and v - lo > band:
            turns.append(k_lo)
            s, hi, k_hi = 1, v, k
    return np.diff(turns).astype(float)


def spans_rates(u, *, factor: float = RATE_SPAN) -> bool:
    """True when the half-cycles of the input ``u`` (1-D, any unit; reversals larger than a tenth of
    its span) last from short to long by more than ``factor`` (10th to 90th percentile of the
    record's time): the record shows the operator at more than one rate, which a rate-dependent
    model needs"""
    h = np.sort(_half_cycles(u))
    if h.size < 2:
        return False
    share = np.cumsum(h) / h.sum()
    lo, hi = h[np.searchsorted(share, 0.1)], h[min(np.searchsorted(share, 0.9), h.size - 1)]
    return bool(hi > factor * lo)


def _rate_scale(prob: Problem) -> float:
    """1 / the record's largest input rate [s / input unit]"""
    rate = np.max(np.abs(np.diff(prob.u))) / prob.dt
    return float(1.0 / rate) if rate > 0 else 0.0


def _design(prob: Problem, d: int, r: np.ndarray, beta: float | None = None) -> np.ndarray:
    """columns [u, F_r1[u], ...] on the problem's comparison window (rate-dependent plays when
    ``beta`` is not None)"""
    ui = prob.sim_input(d)
    F = play_outputs(ui, r) if beta is None else rate_play_outputs(ui, r, beta, prob.dt)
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

    ``optimize_thresholds`` (default True) refines the thresholds by nonlinear least squares;
    ``rate_dependent`` (default False) fits the rate-dependent operator (radii r_i (1 + c |du/dt|),
    see the module doc), which needs a record at more than one rate.

    >>> PrandtlIshlinskiiEstimator(n_operators=16).n_operators
    16
    """

    family = "prandtl-ishlinskii"
    supports_full = False

    def __init__(self, *, n_operators: int = 16, optimize_thresholds: bool = True, rate_dependent: bool = False,
                 dynamics: str = "auto", input_unit: str = "V", output_unit: str = "m",
                 max_dead_time: float | None = None, u_limits=None, seed: int = 0, n_global: int = 8,
                 n_starts: int = 2, max_nfev: int = 60, max_samples: int = 100_000, creep: int = 0,
                 creep_drive: str = "displacement", progress=None):
        super().__init__(dynamics=dynamics, input_unit=input_unit, output_unit=output_unit,
                         max_dead_time=max_dead_time, u_limits=u_limits, seed=seed, n_global=n_global,
                         n_starts=n_starts, max_nfev=max_nfev, max_samples=max_samples, creep=creep,
                         creep_drive=creep_drive, progress=progress)
        self.n_operators = n_operators
        self.optimize_thresholds = optimize_thresholds
        self.rate_dependent = rate_dependent

    @staticmethod
    def _rate_search(prob: Problem, d: int, r0: np.ndarray, T: float):
        """(cost, c, evaluations of the scalar search): the rate coefficient c [s / input unit] for dead
        time ``d`` and thresholds ``r0``, on the grid ``RATE_GRID`` x ``T`` (1 / the largest rate) and
        then by a bounded scalar search between the best grid point's neighbours (the dead time and c
        are searched together: a dead time absorbs part of a rate-dependent loop's widening)"""
        from scipy.optimize import minimize_scalar

        def cost_c(c):
            _, _, res = _weights(prob, _design(prob, d, r0, c))
            return float(res @ res)

        costs = [cost_c(g * T) for g in RATE_GRID]
        k = int(np.argmin(costs))
        if not T > 0:
            return costs[k], 0.0, 0
        lo = RATE_GRID[max(k - 1, 0)] * T
        hi = RATE_GRID[k + 1] * T if k + 1 < len(RATE_GRID) else 3.0 * RATE_GRID[-1] * T
        sol = minimize_scalar(cost_c, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3 * (hi - lo)})
        if sol.fun < costs[k]:
            return float(sol.fun), float(sol.x), int(sol.nfev)
        return costs[k], RATE_GRID[k] * T, int(sol.nfev)

    def _fit(self, prob: Problem, dyn: str, max_d: int):
        from scipy.optimize import least_squares

        n = integer("n_operators", self.n_operators, low=1, high=200)
        if not isinstance(self.rate_dependent, bool):
            raise ParameterError(f"rate_dependent must be True or False, got {self.rate_dependent!r}")
        rd = self.rate_dependent
        r0 = default_thresholds(prob.u, n + 1)[1:]  # r = 0 duplicates the linear term
        span = float(np.ptp(prob.u))
        T = _rate_scale(prob)
        best = None
        nev = 0
        for d in range(0, max_d + 1):
            if rd:  # c for this dead time: the grid, then a bounded scalar search between the best's neighbours
                c, beta, k = self._rate_search(prob, d, r0, T)
                nev += len(RATE_GRID) + k
            else:
                beta = None
            coef, off, res = _weights(prob, _design(prob, d, r0, beta))
            c = float(res @ res)
            nev += 1
            if best is None or c < best[0]:
                best = (c, d, r0, coef, off, beta)
        cost, d, r, coef, off, beta = best
        info = {"n_evaluations": nev, "thresholds": "uniform (hysteresis package default)"}
        if self.optimize_thresholds and n > 1:
            self._report(0.1, "threshold refinement")
            # increasing thresholds by positive log-increments (c fixed)
            def unpack(q):
                return np.cumsum(np.exp(q)) * span, beta

            def fun(q):
                rr, bb = unpack(q)
                _, _, res = _weights(prob, _design(prob, d, rr, bb))
                return res

            inc = np.diff(np.concatenate(([0.0], r0))) / span
            q_r = np.log(inc)
            lo = np.full(n, np.log(1e-4))
            hi = np.full(n, np.log(1.0))
            rng = np.random.default_rng(self.seed)
            starts = [q_r] + [q_r + rng.normal(0, 0.5, n) for _ in range(max(0, self.n_starts - 1))]
            bestq, bestc = None, cost
            nfev = 0
            for i, q0 in enumerate(starts):
                sol = least_squares(fun, q0, bounds=(lo, hi), method="trf", x_scale=1.0,
                                    max_nfev=self.max_nfev, diff_step=1e-4)
                nfev += sol.nfev
                if 2 * sol.cost < bestc:
                    bestq, bestc = sol.x, 2 * sol.cost
                self._report(0.1 + 0.8 * (i + 1) / len(starts), "threshold refinement")
            if bestq is not None and np.all(np.diff(unpack(bestq)[0]) > 0):
                r, beta = unpack(bestq)
                coef, off, _ = _weights(prob, _design(prob, d, r, beta))
                info["thresholds"] = "refined by bounded nonlinear least squares (multi-start)"
            info["n_evaluations"] = int(info["n_evaluations"] + nfev)
        params = pi = PrandtlIshlinskii.from_arrays(float(coef[0]), coef[1:], r)
        model = self._base_model(prob, "quasi-static", hold="zoh", substeps=1)
        info["fixed"] = {"statement": f"{n} play operators with nonnegative weights; thresholds in {self.input_unit}"}
        if rd:
            params = RateDependentPI(pi, float(beta))
            info["rate_dependence"] = {
                "rate_time_s_per_unit": float(beta), "largest_rate_per_s": 1.0 / T if T > 0 else 0.0,
                "radius_growth_at_largest_rate": float(beta / T) if T > 0 else 0.0,
                "statement": "play radii r_i (1 + rate_time |du/dt|), rate_time searched for each dead time on a "
                             "grid, then by a bounded scalar search"}
        return dataclasses.replace(model, params=params, dead_time=d * prob.dt, offset=off), info

    @classmethod
    def simulate_params(cls, model: IdentifiedModel, u, dt, *, x0=None, periodic=False, prob=None, d=0, frac=0.0,
                        u_before=None):
        u = np.ascontiguousarray(u, dtype=float)
        if isinstance(model.params, RateDependentPI):
            return model.params.simulate(u, dt, state=x0)
        return model.params.simulate(u, state=x0)

    @classmethod
    def state_names(cls, model):
        return tuple(f"play{i}_{model.input_unit}" for i in range(model.params.params.n_operators))

    @classmethod
    def params_to_json(cls, model):
        p = model.params.params
        u = model.input_unit
        out = {"p0": {"value": p.p0, "unit": f"m/{u}"},
               "weights": {"value": list(p.weights), "unit": f"m/{u}"},
               "thresholds": {"value": list(p.thresholds), "unit": u}}
        if isinstance(model.params, RateDependentPI):
            out["rate_time"] = {"value": model.params.rate_time, "unit": f"s/{u}"}
        return out

    @classmethod
    def params_from_json(cls, d, proto):
        pi = PrandtlIshlinskii.from_arrays(float(d["p0"]["value"]), [float(v) for v in d["weights"]["value"]],
                                           [float(v) for v in d["thresholds"]["value"]])
        if "rate_time" in d:
            return RateDependentPI(pi, float(d["rate_time"]["value"]))
        return pi

    @classmethod
    def invariants(cls, model):
        p = model.params.params
        out = {"p0": p.p0, "sum_weights": float(sum(p.weights)), "n_operators": p.n_operators}
        if isinstance(model.params, RateDependentPI):
            out["rate_time"] = model.params.rate_time
        return out
