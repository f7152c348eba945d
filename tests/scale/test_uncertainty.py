import numpy as np
import pytest

from piezostage import ParameterError, StageParams
from piezostage.scale import MIN_FACTOR, Spread, Uncertainty


def test_parse_matches_constructor_and_is_canonical():
    a = Uncertainty.parse("k=0.05:uniform, m=0.1")
    b = Uncertainty({"m": 0.1, "k": (0.05, "uniform")})
    assert a == b and a.fields == ("m", "k")
    assert a.spreads["k"] == Spread(spread=0.05, distribution="uniform")
    assert Uncertainty.from_dict(a.to_dict()) == a


@pytest.mark.parametrize("spreads, words", [
    ({"mass": 0.1}, ["'mass'", "expected one of"]),
    ({"u_max": 0.1}, ["u_max", "DAC"]),
    ({"m": -0.1}, ["spread", "-0.1", "'m'"]),
    ({"m": 10.0}, ["spread", "<= 2", "10"]),
    ({"k": (0.95, "uniform")}, ["uniform", "0.95"]),
    ({"k": (0.1, "lognormal")}, ["distribution", "lognormal"]),
    ({"k": "0.1"}, ["'k'", "'0.1'"]),
])
def test_bad_spreads_name_field_and_value(spreads, words):
    with pytest.raises(ParameterError) as exc:
        Uncertainty(spreads)
    for w in words:
        assert w in str(exc.value)


@pytest.mark.parametrize("text", ["m", "m=abc", "=0.1", "m=0.1,m=0.2", ""])
def test_bad_spread_text(text):
    with pytest.raises(ParameterError):
        Uncertainty.parse(text)


def test_spread_on_zero_nominal_is_refused():
    with pytest.raises(ParameterError, match="psi1 has the nominal value 0"):
        Uncertainty({"psi1": 0.1}).check_nominal(StageParams())


def test_draw_depends_only_on_seed_draw_and_own_field():
    one = Uncertainty({"m": 0.1})
    two = Uncertainty({"m": 0.1, "k": 0.2, "beta0": (0.3, "uniform")})
    for b in (0, 7, 123):
        assert one.factors(5, b)["m"] == two.factors(5, b)["m"]
    assert one.factors(5, 1)["m"] != one.factors(6, 1)["m"]
    assert one.factors(5, 1)["m"] != one.factors(5, 2)["m"]
    p = two.draw(StageParams(), 5, 7)
    f = two.factors(5, 7)
    assert p.m == pytest.approx(0.15 * f["m"], rel=1e-15) and p.k == pytest.approx(5.5e6 * f["k"], rel=1e-15)
    assert p.b == StageParams().b


def test_distributions_have_the_stated_spread_and_stay_physical():
    n = 3000
    normal = np.array([Uncertainty({"m": 0.1}).factors(0, b)["m"] for b in range(n)])
    assert abs(np.std(normal) - 0.1) < 0.008 and abs(np.mean(normal) - 1) < 0.006
    assert np.all(np.abs(normal - 1) <= 0.3 + 1e-12)          # truncated at 3 sigma
    uni = np.array([Uncertainty({"m": (0.2, "uniform")}).factors(0, b)["m"] for b in range(n)])
    assert uni.min() >= 0.8 and uni.max() <= 1.2 and abs(np.std(uni) - 0.2 / np.sqrt(3)) < 0.01
    wide = np.array([Uncertainty({"k": 0.8}).factors(1, b)["k"] for b in range(n)])
    assert wide.min() >= MIN_FACTOR and wide.max() <= 1 + 3 * 0.8
    assert np.mean(wide < 0.3) > 0.05   # the truncation at MIN_FACTOR is not a clip that piles up mass there
    assert np.mean(np.isclose(wide, MIN_FACTOR)) < 0.01
