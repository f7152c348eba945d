"""Scenario-based AISMC design (issue 10): the rule / simulation design of
:func:`piezostage.controllers.design.design_aismc`, then its stiffness-estimate settings (and
bandwidth) chosen by simulating candidates on a batch of perturbed plants and taking the best
worst case.

Scenarios: ``draws`` plants of the uncertainty set (default :data:`~.robustness.DEFAULT_UNCERTAINTY`,
seed ``scenario_seed``) around the design model, simulated on the *design stage* (the realism the
design knows: delay, lags, noise, quantisation; not the twin's unmodelled second mode or creep),
multi-frequency reference, 0.4 s, RMS error over the last half. Candidates: the running-mean
window ``k_window`` of the stiffness estimate in :data:`K_WINDOWS_HZ`, its rate ``k_adapt`` in
:data:`K_ADAPTS` and the bandwidth at :data:`F_FACTORS` of the simulation design's. The chosen
candidate has the smallest worst case (then median) among those whose nominal error is at most
:data:`NOMINAL_SLACK` x the base design's. The report then measures it over the set and finds
the largest single stiffness and mass deviations it survives (RMS <= :data:`SURVIVE_PERMILLE`
per mille, no supervisor trip, on a grid of factors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validation import integer
from ..controllers.aismc import AISMC
from ..controllers.design import design_aismc as _design_aismc
from ..controllers.design import design_model
from ..signals.library import multi_reference
from ..simulation.engine import simulate_batch
from .robustness import DEFAULT_UNCERTAINTY, _scaled, as_uncertainty

__all__ = ["design_aismc", "robust_aismc", "robustness_report", "RobustDesignReport", "K_WINDOWS_HZ", "K_ADAPTS", "F_FACTORS",
           "SURVIVE_PERMILLE", "NOMINAL_SLACK"]

K_WINDOWS_HZ = (0.05, 0.1, 0.15)
K_ADAPTS = (3.0, 5.0, 10.0)
#: bandwidth candidates, relative to the simulation design's f_n (which is f_crit / ROBUST_MARGIN): a lower
#: f_n trades tracking for a margin against plants with a higher loop gain (low mass, high T, low k)
F_FACTORS = (0.9, 1.0, 1.1)
NOMINAL_SLACK = 1.1
SURVIVE_PERMILLE = 2.5
_DURATION = 0.4
_STIFF = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4)
_STIFF_UP = (1.1, 1.2, 1.3, 1.4, 1.5, 1.7, 2.0)
_MASS = (1.25, 1.5, 2.0, 2.5, 3.0, 4.0)


@dataclass(frozen=True)
class RobustDesignReport:
    """what the scenario design measured (RMS over the last half, per mille of the reference range)"""

    uncertainty: str
    """the uncertainty set's text"""
    draws: int
    seed: int
    median: float
    worst: float
    nominal: float
    n_tripped: int
    stiffness_range: tuple
    """(lowest, highest) stiffness factor survived alone (grid points; 1.0 if none)"""
    mass_max: float
    """largest mass factor survived alone (grid point; 1.0 if none)"""
    chosen: dict
    """the chosen candidate: k_window [Hz], k_adapt [1/s], f_n [Hz]"""

    def rows(self) -> list[tuple[str, str, str]]:
        """(name, value, unit) rows for the design summary"""
        lo, hi = self.stiffness_range
        return [("robustness set", f"{self.uncertainty} ({self.draws} draws, seed {self.seed}, design stage)", ""),
                ("measured median / worst RMS over the set", f"{self.median:.3g} / {self.worst:.3g}", "per mille"),
                ("supervisor trips over the set", str(self.n_tripped), ""),
                (f"stiffness deviation survived alone (RMS <= {SURVIVE_PERMILLE:g})",
                 f"{100 * (lo - 1):+.0f} % to {100 * (hi - 1):+.0f} %", ""),
                (f"mass deviation survived alone (RMS <= {SURVIVE_PERMILLE:g})", f"up to {100 * (self.mass_max - 1):+.0f} %", "")]


def _errors(gains, plants, realism, seed):
    res = simulate_batch(plants, AISMC(gains), reference=multi_reference(), duration=_DURATION, fs=gains.fs,
                         realism=realism, seed=seed, raise_on_failure=False)
    n0 = res.x.shape[0] // 2
    r = res.r[n0:]
    e = 1000 * np.sqrt(np.mean((res.x[n0:] - r[:, None]) ** 2, axis=0)) / float(np.ptp(r))
    e = np.where(res.status[0] == 0, e, np.inf)
    return e, np.asarray(res.tripped)


def robust_aismc(model, *, uncertainty=None, draws: int = 32, scenario_seed: int = 1, fs: float = 20000.0,
                 axis: str = "x", **design_kw):
    """``(gains, RobustDesignReport)``: the scenario-based design of the module docstring.

    ``model``, ``fs``, ``axis`` and ``design_kw``: as :func:`piezostage.controllers.design.design_aismc`
    (options forced there, e.g. ``k_adapt``, are not searched). ``uncertainty``: an
    :class:`~piezostage.scale.Uncertainty`, its text or None (the default set); ``draws`` scenario
    plants of ``scenario_seed``.
    """
    unc = as_uncertainty(uncertainty)
    draws = integer("draws", draws, low=1)
    scenario_seed = integer("scenario_seed", scenario_seed, low=0)
    base = _design_aismc(model, fs=fs, axis=axis, **design_kw)
    dm = design_model(model, base.fs, axis)
    nominal, realism = dm.params, dm.stage.realism
    unc.check_nominal(nominal)
    plants = [unc.draw(nominal, scenario_seed, b) for b in range(draws)]
    noise_seed = design_kw.get("seed", 0)
    nom_ref = _errors(base, [nominal], realism, noise_seed)[0][0]
    searched = base.k_adapt > 0 and design_kw.get("k_adapt") is None and design_kw.get("bandwidth") is None
    best = None
    if searched:
        for f_fac in F_FACTORS:
            for kw in K_WINDOWS_HZ:
                for ka in K_ADAPTS:
                    g = base.replace(k_window=2 * math.pi * kw, k_adapt=ka, f_n=base.f_n * f_fac)
                    e, _ = _errors(g, [nominal] + plants, realism, noise_seed)
                    if not e[0] <= NOMINAL_SLACK * nom_ref:
                        continue
                    key = (float(np.max(e[1:])), float(np.median(e[1:])))
                    if best is None or key < best[0]:
                        best = (key, g)
    gains = base if best is None else best[1]
    return gains, robustness_report(gains, model, uncertainty=unc, draws=draws, scenario_seed=scenario_seed, axis=axis,
                                    seed=noise_seed)


def robustness_report(gains, model, *, uncertainty=None, draws: int = 32, scenario_seed: int = 1, axis: str = "x",
                      seed: int = 0) -> RobustDesignReport:
    """measure an AISMC design ``gains`` on the design stage of ``model`` (as :func:`robust_aismc`, without
    the search): median / worst over ``draws`` plants of ``uncertainty`` (None: the default set) and the
    largest single stiffness and mass deviations it survives; ``seed`` fixes the sensor noise"""
    unc = as_uncertainty(uncertainty)
    draws = integer("draws", draws, low=1)
    scenario_seed = integer("scenario_seed", scenario_seed, low=0)
    dm = design_model(model, gains.fs, axis)
    nominal, realism = dm.params, dm.stage.realism
    unc.check_nominal(nominal)
    plants = [unc.draw(nominal, scenario_seed, b) for b in range(draws)]
    e, tripped = _errors(gains, [nominal] + plants, realism, seed)
    grid = [{"k": f} for f in _STIFF + _STIFF_UP] + [{"m": f} for f in _MASS]
    dev, dtrip = _errors(gains, [_scaled(nominal, c) for c in grid], realism, seed)
    ok = (dev <= SURVIVE_PERMILLE) & ~dtrip

    def reach(key, factors):
        last = 1.0
        for f in factors:
            if not ok[grid.index({key: f})]:
                break
            last = f
        return last

    return RobustDesignReport(
        uncertainty=_text(unc), draws=draws, seed=scenario_seed, median=float(np.median(e[1:])),
        worst=float(np.max(e[1:])), nominal=float(e[0]), n_tripped=int(np.sum(tripped[1:])),
        stiffness_range=(reach("k", _STIFF), reach("k", _STIFF_UP)), mass_max=reach("m", _MASS),
        chosen={"k_window_hz": gains.k_window / (2 * math.pi), "k_adapt": gains.k_adapt, "f_n": gains.f_n})


def _text(unc) -> str:
    return ",".join(f"{k}={v.spread:g}:{v.distribution}" for k, v in unc.spreads.items())


def design_aismc(model, *, uncertainty=None, **kw):
    """:func:`piezostage.controllers.design.design_aismc` (every keyword the same); with ``uncertainty``
    (an :class:`~piezostage.scale.Uncertainty`, its text, or ``"default"`` for
    :data:`~.robustness.DEFAULT_UNCERTAINTY`) the scenario-based design :func:`robust_aismc` on that
    set (its report: :func:`robust_aismc`)."""
    if uncertainty is None:
        return _design_aismc(model, **kw)
    if isinstance(uncertainty, str) and uncertainty.strip().lower() == "default":
        uncertainty = DEFAULT_UNCERTAINTY
    return robust_aismc(model, uncertainty=uncertainty, **kw)[0]


def _signature():
    import inspect

    base = inspect.signature(_design_aismc)
    extra = inspect.Parameter("uncertainty", inspect.Parameter.KEYWORD_ONLY, default=None)
    return base.replace(parameters=[*base.parameters.values(), extra])


design_aismc.__signature__ = _signature()
