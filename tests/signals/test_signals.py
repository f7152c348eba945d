"""Signals: exact seed formulas and analytic derivatives against numerical differentiation."""


import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import ParameterError

SIGNALS = [
    ps.paper_sine(), ps.paper_multi(), ps.sine_reference(10.0), ps.multi_reference(), ps.transient_reference(),
    ps.multisine(f_min=5, f_max=50, rms=1.0, period=1.0, seed=1),
    ps.Chirp(amplitude=2.0, f0=1.0, f1=20.0, duration=2.0), ps.Chirp(amplitude=1.0, f0=2.0, f1=30.0, duration=2.0, method="exponential"),
    ps.Step(final=5e-6, t0=0.1, rise=0.05), ps.Triangle(low=1.0, high=3.0, frequency=2.0),
    ps.sine_reference(5.0) + ps.Constant(1e-6), 2.0 * ps.paper_sine(),
]


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: type(s).__name__)
def test_derivatives_match_finite_differences(sig):
    t = np.linspace(0.013, 1.7, 777)
    h = 1e-6
    s, sd, sdd = sig.evaluate(t)
    num_d = (sig(t + h) - sig(t - h)) / (2 * h)
    num_dd = (sig.derivative(t + h, 1) - sig.derivative(t - h, 1)) / (2 * h)
    scale_d = np.max(np.abs(sd)) + 1e-30
    scale_dd = np.max(np.abs(sdd)) + 1e-30
    # away from the corners of the triangle / ramp ends the analytic derivatives are exact
    ok = np.ones_like(t, dtype=bool)
    if isinstance(sig, ps.Triangle):
        ph = np.mod(t * sig.f, 0.5)
        ok = (ph > 1e-4) & (ph < 0.5 - 1e-4)
    np.testing.assert_allclose(sd[ok], num_d[ok], atol=1e-5 * scale_d)
    np.testing.assert_allclose(sdd[ok], num_dd[ok], atol=1e-4 * scale_dd)


def test_seed_excitations_are_verbatim():
    t = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(ps.paper_sine()(t), 1 - np.sin(10 * np.pi * t + np.pi / 2), atol=1e-15)
    np.testing.assert_allclose(ps.paper_multi()(t), 3 - 1.8 * np.sin(40 * np.pi * t + np.pi / 2) - 1.2 * np.sin(32 * np.pi * t + np.pi / 2), atol=1e-14)
    lo, hi = ps.paper_multi().bounds()
    assert lo == pytest.approx(0.0, abs=1e-6) and hi == pytest.approx(5.84, abs=0.01)


def test_old_excitation_names_warn_and_give_the_same_signal():
    t = np.linspace(0.0, 0.3, 101)
    for old, new in ((ps.seed_sine, ps.paper_sine), (ps.seed_multi, ps.paper_multi)):
        with pytest.warns(DeprecationWarning, match=new.__name__):
            sig = old()
        np.testing.assert_array_equal(sig(t), new()(t))
        assert sig.name == new().name and sig.name.startswith("paper-")
    assert "seed_sine" not in ps.__all__ and "paper_sine" in ps.__all__


def test_references_method_6_1():
    r = ps.sine_reference(10.0)
    assert r(0.0) == pytest.approx(10e-6) and r(0.05) == pytest.approx(30e-6)
    m = ps.multi_reference()
    lo, hi = m.bounds()
    assert hi - lo == pytest.approx(29.2e-6, rel=0.01) and lo == pytest.approx(10e-6, abs=1e-9)
    tr = ps.transient_reference()
    assert tr(0.0) == pytest.approx(20e-6)


def test_multisine_rms_and_band():
    ms = ps.multisine(f_min=5, f_max=150, rms=50.0, period=8192 / 750, seed=0)
    t = np.arange(8192) / 750
    assert np.std(ms(t)) == pytest.approx(50.0, rel=1e-3)
    assert ms.frequencies.min() >= 5 and ms.frequencies.max() <= 150


def test_bad_signal_arguments():
    with pytest.raises(ParameterError, match="frequency"):
        ps.sine_reference(-1.0)
    with pytest.raises(ParameterError, match="f_max"):
        ps.multisine(f_min=10, f_max=5, rms=1, period=1)
    with pytest.raises(ParameterError, match="high"):
        ps.Triangle(low=2, high=1, frequency=1)
    with pytest.raises(ValueError, match="order"):
        ps.paper_sine().derivative(0.0, 3)
