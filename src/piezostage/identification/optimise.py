"""The multi-start bounded least-squares optimiser shared by the estimators.

:class:`ParamSpec` describes one fitted parameter (bounds, log or linear scaling); :func:`optimise`
runs a global stage (Latin-hypercube candidates around the guess, or a profile over one parameter)
and bounded trust-region local fits (``scipy.optimize.least_squares``) from the best few, seeded
and so reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["ParamSpec", "optimise"]


@dataclass
class ParamSpec:
    """a fitted parameter: name, unit, initial value, bounds, log-scaled or linear with a scale"""

    name: str
    unit: str
    value: float
    lower: float = -math.inf
    upper: float = math.inf
    log: bool = False
    scale: float = 1.0

    def to_z(self, v: float) -> float:
        return math.log(v) if self.log else v / self.scale

    def from_z(self, z: float) -> float:
        return math.exp(z) if self.log else z * self.scale

    def z_bounds(self) -> tuple[float, float]:
        if self.log:
            return (math.log(self.lower) if self.lower > 0 else -math.inf,
                    math.log(self.upper) if math.isfinite(self.upper) else math.inf)
        return self.lower / self.scale, self.upper / self.scale


def optimise(specs: list[ParamSpec], fun: Callable[[np.ndarray], np.ndarray], *, seed: int, n_global: int,
              n_starts: int, spread: float, max_nfev: int, progress=None, label: str = "",
              profile: tuple[int, np.ndarray] | None = None, x_scale="jac") -> tuple[np.ndarray, float, dict]:
    """global stage + bounded least squares over the parameters ``specs``; ``fun(values)`` -> residual.

    Global stage: with ``profile = (i, grid)`` a profile over parameter i (the others fitted by a
    short local least squares at every grid value, the best ``n_starts`` kept as starts); otherwise
    ``n_global`` Latin-hypercube candidates within a factor ``spread`` of the guess, the best
    ``n_starts`` kept. Each start gets a short local fit, the best one a full local fit. ``x_scale``
    is passed to ``least_squares`` for the local fits ("jac", or 1.0 when the ParamSpec scaling
    already makes the variables comparable: it follows long, flat valleys in far fewer steps)."""
    from scipy.optimize import least_squares
    from scipy.stats import qmc

    lo = np.array([s.z_bounds()[0] for s in specs])
    hi = np.array([s.z_bounds()[1] for s in specs])
    z0 = np.array([s.to_z(min(max(s.value, s.lower), s.upper)) for s in specs])
    eps = 1e-9 * np.maximum(1.0, np.abs(z0))
    z0 = np.clip(z0, np.where(np.isfinite(lo), lo + eps, lo), np.where(np.isfinite(hi), hi - eps, hi))
    n_eval = [0]

    def values(z):
        return np.array([s.from_z(v) for s, v in zip(specs, z)])

    def rfun(z):
        n_eval[0] += 1
        r = fun(values(z))
        return r

    def cost(z):
        r = rfun(z)
        return float(r @ r)

    info: dict = {"n_global": 0, "n_starts": 0}
    starts = [z0]
    if profile is not None and len(specs) > 1:
        i_p, grid = profile
        free = [j for j in range(len(specs)) if j != i_p]
        found = []
        for gi, gv in enumerate(grid):
            zp = specs[i_p].to_z(float(gv))

            def rsub(zf, zp=zp):
                z = np.empty(len(specs))
                z[i_p] = zp
                z[free] = zf
                return rfun(z)

            zf0 = z0[free]
            res = least_squares(rsub, zf0, bounds=(lo[free], hi[free]), method="trf", x_scale="jac",
                                max_nfev=max(5, max_nfev // 20), ftol=1e-10, xtol=1e-10, gtol=1e-10)
            z = np.empty(len(specs))
            z[i_p] = zp
            z[free] = res.x
            found.append((float(res.cost), z))
            if progress is not None:
                progress(0.5 * (gi + 1) / len(grid), f"{label}global stage (profile of {specs[i_p].name})")
        found.sort(key=lambda t: t[0])
        info["n_global"] = len(grid)
        info["global_stage"] = f"profile over {specs[i_p].name} ({len(grid)} values)"
        starts = [z0] + [z for _, z in found[:max(1, n_starts - 1)]]  # the data-driven guess always competes
    elif n_global > 0 and len(specs) > 0:
        width = np.array([math.log(spread) if s.log else (spread - 1.0) * max(abs(v), 1.0) for s, v in zip(specs, z0)])
        sampler = qmc.LatinHypercube(d=len(specs), seed=np.random.default_rng(seed))
        pts = z0 + (2.0 * sampler.random(n_global) - 1.0) * width
        pts = np.clip(pts, np.where(np.isfinite(lo), lo + eps, -1e300), np.where(np.isfinite(hi), hi - eps, 1e300))
        costs = []
        for i, p in enumerate(pts):
            costs.append(cost(p))
            if progress is not None:
                progress(0.3 * (i + 1) / n_global, f"{label}global stage")
        info["n_global"] = n_global
        info["global_stage"] = f"{n_global} Latin-hypercube candidates"
        order = np.argsort(costs)
        c0 = cost(z0)
        starts = [z0] + [pts[i] for i in order[: max(0, n_starts - 1)] if costs[i] < 10 * c0 + 1e-300]
    def inside(z):
        e = 1e-9 * np.maximum(1.0, np.abs(z))
        return np.clip(z, np.where(np.isfinite(lo), lo + e, lo), np.where(np.isfinite(hi), hi - e, hi))

    starts = [inside(z) for z in starts]
    best = None
    for i, zs in enumerate(starts):
        res = least_squares(rfun, zs, bounds=(lo, hi), method="trf", x_scale=x_scale, max_nfev=max(10, max_nfev // 4)
                            if len(starts) > 1 else max_nfev, ftol=1e-15, xtol=1e-15, gtol=1e-15)
        if best is None or res.cost < best.cost:
            best = res
        if progress is not None:
            progress(0.3 + 0.4 * (i + 1) / len(starts), f"{label}multi-start")
    info["n_starts"] = len(starts)
    if len(starts) > 1:
        best = least_squares(rfun, best.x, bounds=(lo, hi), method="trf", x_scale=x_scale, max_nfev=max_nfev,
                             ftol=1e-15, xtol=1e-15, gtol=1e-15)
    if progress is not None:
        progress(1.0, f"{label}local stage")
    info["n_evaluations"] = n_eval[0]
    info["local_status"] = int(best.status)
    info["local_message"] = str(best.message)
    return values(best.x), float(2.0 * best.cost), info

