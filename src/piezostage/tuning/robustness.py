"""Measured robustness of one controller: named plant deviations and an uncertainty set, on the
simulated twin (issue 10).

* :data:`DEFAULT_UNCERTAINTY`: the default set, uniform +-30 % in m, k, beta0, sigma1, psi3 and
  +-10 % in T (the force per volt);
* :func:`deviation_cases`: a controller on the nominal plant and on named relative deviations of it
  (e.g. ``{"mass x2": {"m": 2.0}}``), one batched run -> RMS / max error [per mille] and the
  supervisor's trips per case;
* :func:`uncertainty_study`: the same controller on N draws of an :class:`~piezostage.scale.Uncertainty`
  (:func:`~piezostage.scale.monte_carlo`) -> median, worst, quantiles, trips and failures.

Both use the plant's realism without its fixed mismatch (the deviations replace it) and score the
tracking error over the last half of the run (per mille of the reference range over that window).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import integer, real
from ..errors import ParameterError
from ..simulation.metrics import error_stats
from ..models.params import StageParams
from ..models.twin import Stage
from ..scale.uncertainty import Uncertainty
from ..simulation.engine import simulate_batch

__all__ = ["DEFAULT_UNCERTAINTY", "STANDARD_CASES", "CaseResult", "StudySummary", "deviation_cases",
           "uncertainty_study", "as_uncertainty", "plant_and_realism"]

#: the default uncertainty set of the robust design and of benchmarks/bench_robustness.py (issue 10)
DEFAULT_UNCERTAINTY = "m=0.3:uniform,k=0.3:uniform,beta0=0.3:uniform,sigma1=0.3:uniform,psi3=0.3:uniform,T=0.1:uniform"
#: the single deviations the issue names (relative factors of StageParams fields)
STANDARD_CASES = {"nominal": {}, "mass x2": {"m": 2.0}, "stiffness x0.7": {"k": 0.7}, "stiffness x1.3": {"k": 1.3}}


def as_uncertainty(uncertainty) -> Uncertainty:
    """an :class:`Uncertainty` from ``uncertainty``: itself, its text (``"m=0.3:uniform,..."``), a dict, or None
    (the default set)"""
    if uncertainty is None:
        uncertainty = DEFAULT_UNCERTAINTY
    if isinstance(uncertainty, Uncertainty):
        return uncertainty
    if isinstance(uncertainty, str):
        return Uncertainty.parse(uncertainty)
    if isinstance(uncertainty, dict):
        return Uncertainty(uncertainty)
    raise ParameterError(f"uncertainty must be an Uncertainty, its text (e.g. {DEFAULT_UNCERTAINTY!r}) or a dict, "
                         f"got {type(uncertainty).__name__}")


def plant_and_realism(plant, axis: str = "x"):
    """(nominal StageParams, realism without the fixed mismatch) of a Stage, or (params, ideal) of StageParams"""
    from ..models.twin import Realism

    if isinstance(plant, Stage):
        return plant.nominal_params(axis), plant.realism.replace(mismatch=None)
    if isinstance(plant, StageParams):
        return plant, Realism.ideal()
    raise ParameterError(f"plant must be a Stage or a StageParams, got {type(plant).__name__}")


@dataclass(frozen=True)
class CaseResult:
    """one plant deviation: its factors, the RMS and largest error [per mille of the reference range]
    over the last half, whether the run finished and whether the supervisor tripped"""

    name: str
    """the deviation's name"""
    factors: dict
    """field -> relative factor"""
    e_rms_permille: float
    """RMS error [per mille]"""
    e_max_permille: float
    """largest error [per mille]"""
    ok: bool
    """the run finished (no divergence)"""
    tripped: bool
    """the supervisor tripped"""


def _scaled(nominal: StageParams, factors: dict) -> StageParams:
    values = nominal.to_dict()
    for name, f in factors.items():
        if name not in values or name in ("u_min", "u_max"):
            raise ParameterError(f"unknown plant parameter {name!r} in a deviation case")
        values[name] = values[name] * real(f"factor of {name}", f, positive=True)
    return StageParams.from_dict(values)


def deviation_cases(controller, plant, cases: dict | None = None, *, reference, duration: float = 0.4,
                    seed: int = 0, axis: str = "x") -> list[CaseResult]:
    """``controller`` on ``plant`` (a Stage: its nominal parameters of ``axis`` and realism without the
    fixed mismatch) with each of ``cases``' relative deviations (name -> {field: factor}; default
    :data:`STANDARD_CASES`), one batched run of ``duration`` [s] at the controller's rate; case b has
    the noise of draw b of ``seed``. ``reference`` [m]: a Signal or samples."""
    cases = dict(STANDARD_CASES if cases is None else cases)
    if not cases:
        raise ParameterError("cases must name at least one plant deviation")
    nominal, realism = plant_and_realism(plant, axis)
    plants = [_scaled(nominal, f) for f in cases.values()]
    fs = 1.0 / controller.dt
    res = simulate_batch(plants, controller, reference=reference, duration=real("duration", duration, positive=True),
                         fs=fs, realism=realism, seed=integer("seed", seed, low=0), raise_on_failure=False)
    n0 = res.x.shape[0] // 2
    r = res.r[n0:]
    span = float(np.ptp(r))
    out = []
    for b, (name, factors) in enumerate(cases.items()):
        ok = bool(res.status[0, b] == 0)
        st = error_stats(res.x[n0:, b] - r, span) if ok else {"e_rms_permille": np.inf, "e_max_permille": np.inf}
        out.append(CaseResult(name=name, factors=dict(factors), e_rms_permille=float(st["e_rms_permille"]),
                              e_max_permille=float(st["e_max_permille"]), ok=ok, tripped=bool(res.tripped[b])))
    return out


@dataclass(frozen=True)
class StudySummary:
    """a controller over the draws of an uncertainty set (RMS error over the last half, per mille)"""

    uncertainty: Uncertainty
    """the uncertainty set"""
    draws: int
    """number of draws"""
    seed: int
    """the seed of the draws"""
    e_rms_permille: np.ndarray
    """(n,) per draw (inf for a draw that did not run to the end)"""
    tripped: np.ndarray
    """(n,) bool: the supervisor tripped in that draw"""
    factors: dict
    """field -> (n,) the draw's relative factor of each uncertain field"""

    @property
    def median(self) -> float:
        return float(np.median(self.e_rms_permille))

    @property
    def worst(self) -> float:
        return float(np.max(self.e_rms_permille))

    @property
    def n_failed(self) -> int:
        return int(np.sum(~np.isfinite(self.e_rms_permille)))

    @property
    def n_tripped(self) -> int:
        return int(np.sum(self.tripped))

    def quantile(self, q: float) -> float:
        """the ``q`` quantile (0 to 1) of the per-draw RMS error [per mille]"""
        return float(np.quantile(self.e_rms_permille, q))

    def above(self, limit: float) -> int:
        """number of draws with an RMS error above ``limit`` [per mille] (failed draws included)"""
        return int(np.sum(self.e_rms_permille > limit))

    def worst_draws(self, n: int = 10) -> list[int]:
        """the indices of the ``n`` draws with the largest RMS error, worst first"""
        return [int(i) for i in np.argsort(-self.e_rms_permille, kind="stable")[:n]]


def uncertainty_study(controller, plant, uncertainty=None, *, reference, duration: float = 0.4, draws: int = 256,
                      seed: int = 0, axis: str = "x", threads: int | None = None) -> StudySummary:
    """``controller`` on ``draws`` plants of ``uncertainty`` (default :data:`DEFAULT_UNCERTAINTY`) around
    ``plant`` (:func:`~piezostage.scale.monte_carlo` with the last half as window): ``reference`` [m] a
    Signal or samples, ``duration`` [s], ``seed`` of the draws and their noise, ``axis`` of a Stage,
    ``threads`` of the batched run (None: numba's default)"""
    from ..scale.montecarlo import monte_carlo

    unc = as_uncertainty(uncertainty)
    nominal, _ = plant_and_realism(plant, axis)
    res = monte_carlo(controller, unc, reference=reference, duration=duration, draws=draws, seed=seed, plant=plant,
                      axis=axis, threads=threads)
    e = np.where(res.ok, res.metrics["e_rms_permille"], np.inf)
    nom = nominal.to_dict()
    factors = {f: np.asarray(res.params[f]) / nom[f] for f in unc.fields}
    return StudySummary(uncertainty=unc, draws=draws, seed=seed, e_rms_permille=np.asarray(e, dtype=float),
                        tripped=np.asarray(res.tripped), factors=factors)
