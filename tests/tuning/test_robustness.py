"""tuning.robustness: named deviations and uncertainty studies measured on the twin (short runs)."""

import numpy as np
import pytest

import piezostage as ps
from piezostage.tuning import DEFAULT_UNCERTAINTY, as_uncertainty, deviation_cases, uncertainty_study


@pytest.fixture(scope="module")
def pid(twin):
    return ps.PID(ps.design_pid(twin))


def test_deviation_cases_see_what_a_deviation_does(pid, twin):
    cases = deviation_cases(pid, twin, {"nominal": {}, "mass x2": {"m": 2.0}}, reference=ps.multi_reference(),
                            duration=0.1)
    nom, heavy = cases
    assert nom.name == "nominal" and heavy.factors == {"m": 2.0}
    assert nom.ok and heavy.ok and not nom.tripped
    # the PID is tuned for the nominal mass: doubling it costs accuracy
    assert heavy.e_rms_permille > 2 * nom.e_rms_permille
    assert nom.e_max_permille >= nom.e_rms_permille


def test_deviation_cases_count_supervisor_trips(twin):
    """an AISMC forced far too aggressive trips its supervisor; the case says so"""
    g = ps.design_aismc(twin, auto=False)
    wild = ps.AISMC(g.replace(f_n=5 * g.f_n))
    (case,) = deviation_cases(wild, twin, {"nominal": {}}, reference=ps.transient_reference(), duration=0.02)
    assert case.tripped


def test_uncertainty_study_is_the_monte_carlo_of_the_same_draws(pid, twin):
    st = uncertainty_study(pid, twin, "k=0.3:uniform", reference=ps.multi_reference(), duration=0.05, draws=4, seed=3)
    mc = ps.scale.monte_carlo(pid, "k=0.3:uniform", reference=ps.multi_reference(), duration=0.05, draws=4, seed=3,
                              plant=twin)
    np.testing.assert_array_equal(st.e_rms_permille, mc.metrics["e_rms_permille"])
    assert st.worst == pytest.approx(np.max(mc.metrics["e_rms_permille"]))
    assert st.n_failed == 0 and st.n_tripped == 0
    assert set(st.factors) == {"k"} and np.all(np.abs(st.factors["k"] - 1) <= 0.3 + 1e-12)
    assert st.worst_draws(1) == [int(np.argmax(st.e_rms_permille))]


def test_uncertainty_spellings_and_errors():
    assert as_uncertainty(None) == ps.scale.Uncertainty.parse(DEFAULT_UNCERTAINTY)
    assert as_uncertainty({"m": 0.1}) == ps.scale.Uncertainty.parse("m=0.1")
    with pytest.raises(ps.ParameterError, match="uncertainty must be"):
        as_uncertainty(0.3)
    with pytest.raises(ps.ParameterError, match="deviation case"):
        deviation_cases(ps.PID(ps.design_pid(ps.digital_twin())), ps.digital_twin(), {"bad": {"mass": 2.0}},
                        reference=ps.multi_reference(), duration=0.01)
