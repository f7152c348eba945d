"""tuning.aismc: the scenario-based AISMC design and its measured report (short runs: rule-based base
design, a handful of scenario plants)."""

import inspect
import math

import pytest

import piezostage as ps
from piezostage.tuning import RobustDesignReport, robust_aismc, robustness_report
from piezostage.tuning.aismc import F_FACTORS, K_ADAPTS, K_WINDOWS_HZ


@pytest.fixture(scope="module")
def searched(twin):
    return robust_aismc(twin, uncertainty="k=0.3:uniform,T=0.1:uniform", draws=4, auto=False)


def test_search_picks_a_candidate_and_reports_it(searched, twin):
    gains, rep = searched
    assert isinstance(rep, RobustDesignReport)
    assert gains.k_adapt in K_ADAPTS
    assert any(math.isclose(gains.k_window, 2 * math.pi * w) for w in K_WINDOWS_HZ)
    assert rep.chosen["k_adapt"] == gains.k_adapt
    base = ps.controllers.design_aismc_rules(twin)
    assert len(F_FACTORS) > 1 and any(math.isclose(gains.f_n, f * base.f_n) for f in F_FACTORS)
    assert rep.chosen["f_n"] == gains.f_n
    assert rep.draws == 4 and rep.uncertainty == "k=0.3:uniform,T=0.1:uniform"
    assert 0 < rep.nominal <= rep.worst and rep.median <= rep.worst
    lo, hi = rep.stiffness_range
    assert lo <= 1.0 <= hi and rep.mass_max >= 1.0
    names = [r[0] for r in rep.rows()]
    assert any("median / worst" in n for n in names) and any("stiffness deviation" in n for n in names)


def test_search_is_no_worse_than_the_base_design_on_its_scenarios(searched, twin):
    gains, rep = searched
    base = ps.controllers.design_aismc_rules(twin)
    base_rep = robustness_report(base, twin, uncertainty="k=0.3:uniform,T=0.1:uniform", draws=4)
    assert rep.worst <= base_rep.worst * (1 + 1e-9)


def test_survival_region_shrinks_without_the_stiffness_estimate(twin):
    """the report measures: the as-written design (no estimate) survives a smaller stiffness deviation"""
    g = ps.controllers.design_aismc_rules(twin)
    with_est = robustness_report(g, twin, draws=2)
    without = robustness_report(g.replace(k_adapt=0.0), twin, draws=2)
    assert with_est.stiffness_range[0] < without.stiffness_range[0]


def test_design_aismc_takes_an_uncertainty(twin):
    assert "uncertainty" in inspect.signature(ps.design_aismc).parameters
    assert ps.tuning.family("aismc").accepts("uncertainty")
    g = ps.design_aismc(twin, auto=False, uncertainty="k=0.3:uniform,T=0.1:uniform", draws=4)
    assert g == robust_aismc(twin, uncertainty="k=0.3:uniform,T=0.1:uniform", draws=4, auto=False)[0]
    assert ps.design_aismc(twin, auto=False) == ps.controllers.design_aismc_rules(twin)
    with pytest.raises(ps.ParameterError, match="unknown uncertain parameter"):
        ps.design_aismc(twin, auto=False, uncertainty="mass=0.3")
