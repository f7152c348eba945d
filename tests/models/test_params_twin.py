"""Stage parameters, the digital twin and the METHOD §6.7 plant checks."""

import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import ParameterError
from piezostage.models import REPORTED_IDENTIFICATION_SETS, StageParams


def test_defaults_are_method_1_5():
    p = StageParams()
    assert (p.m, p.k, p.b, p.g_u, p.c) == pytest.approx((0.15, 5.5e6, 40.0, 68.5, 55.0))
    assert p.psi == (0.0, 4.7e13, 0.0)
    assert p.z_sat == pytest.approx(20e-6)


@pytest.mark.parametrize("field,value", [("m", -0.1), ("m", 0.0), ("k", math.nan), ("b", -1.0), ("beta0", math.inf),
                                         ("sigma0", 0.0), ("u_max", -1.0)])
def test_bad_parameters_name_the_field(field, value):
    with pytest.raises(ParameterError, match=field):
        StageParams(**{field: value})


def test_bad_psi():
    with pytest.raises(ParameterError, match="psi"):
        StageParams(psi=(1.0, 2.0))
    with pytest.raises(ParameterError, match="psi3"):
        StageParams(psi=(0.0, math.nan, 0.0))


def test_dict_round_trip_and_unknown_keys():
    p = StageParams(m=0.2, psi=(0.0, 1e13, 2e20))
    assert StageParams.from_dict(p.to_dict()) == p
    with pytest.raises(ParameterError, match="mass"):
        StageParams.from_dict({"mass": 1.0})


def test_invariants_are_scale_free():
    p = StageParams()
    s = 3.0
    q = p.replace(m=p.m * s, b=p.b * s, k=p.k * s, T=p.T * s, psi=tuple(v * s for v in p.psi), beta0=p.beta0 * s,
                  beta1=p.beta1 * s, beta2=p.beta2 * s)
    for key, v in p.invariants().items():
        assert q.invariants()[key] == pytest.approx(v, rel=1e-12)


def test_resonances_method_6_7():
    r = StageParams().resonances_hz()
    assert r["saturated"] == pytest.approx(964, rel=0.05)
    assert r["small_signal"] == pytest.approx(1125, rel=0.05)


def test_twin_mismatch_and_ideal():
    tw = ps.digital_twin()
    nom, true = tw.nominal_params("x"), tw.true_params("x")
    assert true.m == pytest.approx(nom.m * 1.05)
    assert true.k == pytest.approx(nom.k * 0.95)
    assert true.b == pytest.approx(nom.b * 1.20)
    assert true.beta0 == pytest.approx(nom.beta0 * 0.85)
    assert true.sigma1 == pytest.approx(nom.sigma1 * 1.10)
    assert true.g_u == pytest.approx(nom.g_u * 0.97)
    assert true.psi[1] == pytest.approx(nom.psi[1] * 1.20)
    ideal = ps.digital_twin(ideal=True)
    assert ideal.true_params("x") == ideal.nominal_params("x")
    assert ideal.realism.is_ideal and not tw.realism.is_ideal
    assert tw.coupling_matrix()[0, 1] == pytest.approx(0.01) and tw.coupling_matrix()[2, 0] == 0.0
    with pytest.raises(ParameterError, match="unknown realism option"):
        ps.digital_twin(noise=1.0)
    with pytest.raises(ParameterError, match="axis"):
        tw.true_params("w")


def test_reported_sets_verbatim():
    s1, s2 = REPORTED_IDENTIFICATION_SETS
    assert s1["verbatim"]["sigma0X"] == "30, 500" and s1["values"]["sigma0"] == 30500.0
    assert s2["values"]["beta0"] == 1.06e4 and "nm" in s2["unit_hypothesis"]
    assert ps.digital_twin().reported_identification_sets is REPORTED_IDENTIFICATION_SETS


def _loop(stage_params):
    """full-range 0 -> 7.5 V -> 0 cycles at 1 Hz on the bare model; returns u, x of the 2nd cycle"""
    sig = ps.Sines(3.75, [-3.75], [1.0], [math.pi / 2], unit="V")
    res = ps.simulate(stage_params, excitation=sig, duration=2.0, fs=10e3, substeps=10)
    sel = res.t >= 1.0
    return res.u[sel, 0], res.x[sel, 0]


def loop_width(u, x):
    """largest vertical distance between the ascending and descending branches"""
    k = int(np.argmax(u))
    up_u, up_x = u[: k + 1], x[: k + 1]
    dn_u, dn_x = u[k:][::-1], x[k:][::-1]
    grid = np.linspace(max(up_u.min(), dn_u.min()), u.max(), 400)
    au = np.interp(grid, *np.unique(np.c_[up_u, up_x], axis=0).T)
    ad = np.interp(grid, *np.unique(np.c_[dn_u, dn_x], axis=0).T)
    return float(np.max(np.abs(ad - au)))


def test_full_range_cycle_span_and_loop_width():
    u, x = _loop(StageParams())
    span = x.max() - x.min()
    assert 70e-6 <= span <= 80e-6
    width = loop_width(u, x) / span
    assert 0.10 <= width <= 0.13


def test_paper_sine_range():
    res = ps.simulate(StageParams(), excitation=ps.paper_sine(), duration=1.0, fs=20e3)
    x = res.x[res.t >= 0.4, 0]
    assert 2.0e-6 <= x.min() <= 4.0e-6
    assert 20.0e-6 <= x.max() <= 23.0e-6
