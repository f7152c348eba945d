"""Quasi-static equilibria: the static displacement and the reachable band (METHOD §1.3 P4)."""

import pytest

from piezostage.models import StageParams, reachable_band, static_displacement


def test_static_displacement_balances_the_force():
    p = StageParams()
    for force in (1.0, 40.0, 300.0):
        x = static_displacement(p, force)
        assert p.k * x + float(p.Psi(x)) == pytest.approx(force, rel=1e-12)
    assert static_displacement(p, 0.0) == 0.0 and static_displacement(p, -5.0) == 0.0
    # a softening polynomial needs a wider bracket than force / k
    soft = p.replace(psi=(0.0, -1e14, 0.0))  # still monotone up to the solution
    x = static_displacement(soft, 300.0)
    assert x > 300.0 / soft.k and soft.k * x + float(soft.Psi(x)) == pytest.approx(300.0, rel=1e-9)


def test_reachable_band_of_the_nominal_model():
    p = StageParams()
    lo, hi = reachable_band(p)
    # P4: k x + Psi(x) = beta0 sigma0 / sigma1 = 40 N at u = 0 -> about beta0/(sigma1 k) = 7.27 um
    assert lo == pytest.approx(p.beta0 * p.z_sat / p.k, rel=0.01)
    assert p.k * lo + float(p.Psi(lo)) == pytest.approx(p.beta0 * p.z_sat, rel=1e-9)
    # ascending branch at u_max: k x + Psi(x) = g_u u_max - 40 N (METHOD §1.5: full-range cycle tops at 81.8 um)
    assert p.k * hi + float(p.Psi(hi)) == pytest.approx(p.g_u * p.u_max - p.beta0 * p.z_sat, rel=1e-9)
    assert 78e-6 < hi < 84e-6
    assert reachable_band(p.replace(beta0=0.0)) == (0.0, pytest.approx(hi, rel=0.1))


def test_reachable_band_memo_gives_the_computed_band():
    """the band is memoised on the (hashable) parameters: the same numbers as the bisection itself, a changed
    parameter set gets its own band"""
    from piezostage.models import statics

    p = StageParams()
    assert reachable_band(p) == statics._band.__wrapped__(p)
    assert reachable_band(p) == reachable_band(StageParams())
    wider = p.replace(u_max=p.u_max * 1.2)
    assert reachable_band(wider)[1] > reachable_band(p)[1]
    assert reachable_band(wider) == statics._band.__wrapped__(wider)
