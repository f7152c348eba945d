"""design_aismc(variant="as-written"): METHOD §3.8 as written (issue 11 item 8), beside the robust default."""

import math

import pytest

import piezostage as ps
from piezostage.controllers.aismc import AISMCGains
from piezostage.controllers.design import design_model

FS = 20000.0


@pytest.fixture(scope="module")
def twin():
    return ps.digital_twin()


def test_as_written_is_the_rule_design_of_method_3_8(twin):
    g = ps.design_aismc(twin, fs=FS, variant="as-written")
    tau = design_model(twin, FS).tau_loop
    p = twin.nominal_params("x")
    # the §3.8 rules: w_n tau_loop = 0.35 (below 0.5 f_1 here), a T_s = 0.25, p_o = 2 pi 2 kHz, rho_l = 0.5
    assert 2 * math.pi * g.f_n * tau == pytest.approx(0.35)
    assert g.a == pytest.approx(0.25 * FS) and g.p_o == pytest.approx(2 * math.pi * 2000.0)
    assert g.l0 == pytest.approx(0.5 * p.m * g.a**2 / (4 * p.beta0))
    assert (g.K0, g.mu, g.K_max, g.gamma, g.l1) == pytest.approx((50.0, 5.0, 2000.0, 2e5, 2e3))
    # Eq. (7) and §3.5 literally, no stiffness estimate, and the gains say so
    assert (g.lag_compensation, g.layer_lag, g.k_adapt) == (0.0, 0.0, 0.0)
    assert g.variant == "as-written"
    # the rule design: no simulation search, auto or not
    assert ps.design_aismc(twin, fs=FS, variant="as-written", auto=False) == g
    # a forced value still wins
    assert ps.design_aismc(twin, fs=FS, variant="as-written", lag_compensation=1e-4).lag_compensation == 1e-4


def test_robust_gains_say_robust_and_hand_built_gains_custom(twin):
    g = ps.design_aismc(twin, fs=FS, auto=False)
    assert g.variant == "robust" and g.lag_compensation > 0 and g.k_adapt > 0
    hand = AISMCGains(model=twin.nominal_params("x"), fs=FS)
    assert hand.variant == "custom"
    assert AISMCGains.from_dict(g.to_dict()) == g
    with pytest.raises(ps.ParameterError, match="variant"):
        hand.replace(variant="paper")
