"""Broadband excitations: multisine phases, lines and crest factor; the tapered log chirp."""

import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import ParameterError
from piezostage.signals import crest_factor, log_chirp, multisine


def _num_derivatives(sig, t, h=1e-7):
    return (sig(t + h) - sig(t - h)) / (2 * h), (sig.derivative(t + h, 1) - sig.derivative(t - h, 1)) / (2 * h)


@pytest.mark.parametrize("sig", [
    multisine(f_min=10, f_max=400, rms=0.1, period=0.1, phases="schroeder", offset=2.0),
    multisine(f_min=10, f_max=400, rms=0.1, period=0.1, crest_iterations=50, fs=20e3),
    multisine(f_min=10, f_max=400, rms=0.1, period=0.1, lines="random-odd", seed=4),
    log_chirp(f0=5.0, f1=200.0, duration=1.0, amplitude=0.3, offset=1.0, taper=0.1),
], ids=["schroeder", "clipped", "random-odd", "log-chirp-tapered"])
def test_exact_derivatives(sig):
    t = np.linspace(0.0011, 0.9989, 1501)
    s, sd, sdd = sig.evaluate(t)
    nd, ndd = _num_derivatives(sig, t)
    np.testing.assert_allclose(sd, nd, atol=2e-6 * np.max(np.abs(sd)))
    np.testing.assert_allclose(sdd, ndd, atol=2e-5 * np.max(np.abs(sdd)))


def test_default_multisine_is_the_old_random_phase_multisine():
    ms = multisine(f_min=5.0, f_max=150.0, rms=50.0, period=2.0, seed=7)
    k = np.arange(10, 301)
    rng = np.random.default_rng(7)
    np.testing.assert_array_equal(ms.frequencies, k / 2.0)
    np.testing.assert_array_equal(ms.phases, rng.uniform(0, 2 * np.pi, k.size))
    np.testing.assert_allclose(ms.amplitudes, 50.0 * math.sqrt(2.0 / k.size))
    assert ms.rms == pytest.approx(50.0)


def test_multisine_is_periodic_and_has_the_rms():
    ms = multisine(f_min=20, f_max=2000, rms=0.05, period=0.05, phases="schroeder", offset=3.0)
    t = np.arange(1000) / 20e3
    np.testing.assert_allclose(ms(t + ms.period), ms(t), atol=1e-12)
    assert np.std(ms(t)) == pytest.approx(0.05, rel=1e-9)
    assert np.mean(ms(t)) == pytest.approx(3.0, abs=1e-12)


def test_crest_factor_schroeder_and_clipping():
    kw = dict(f_min=5, f_max=2000, rms=1.0, period=0.2)
    fs = 20e3
    n = int(0.2 * fs)
    cf = {name: crest_factor(sig(np.arange(n) / fs)) for name, sig in [
        ("random", multisine(**kw, seed=1)),
        ("schroeder", multisine(**kw, phases="schroeder")),
        ("clipped", multisine(**kw, phases="schroeder", crest_iterations=100, fs=fs)),
    ]}
    assert cf["schroeder"] < cf["random"]
    assert cf["clipped"] < cf["schroeder"] and cf["clipped"] < 1.6
    assert multisine(**kw, phases="schroeder", crest_iterations=100, fs=fs).crest(fs) == pytest.approx(cf["clipped"])


def test_line_selection():
    odd = multisine(f_min=1, f_max=100, rms=1, period=1.0, lines="odd")
    assert np.all(odd.harmonics % 2 == 1) and odd.harmonics.size == 50
    ro = multisine(f_min=1, f_max=100, rms=1, period=1.0, lines="random-odd", group=5, seed=3)
    assert np.all(ro.harmonics % 2 == 1) and ro.harmonics.size == 40
    for g in range(10):   # one odd line out of each group of five is missing
        grp = np.arange(1 + 10 * g, 11 + 10 * g, 2)
        assert np.isin(grp, ro.harmonics).sum() == 4
    lg = multisine(f_min=1, f_max=1000, rms=1, period=1.0, spacing="log", n_lines=30)
    r = lg.frequencies[1:] / lg.frequencies[:-1]
    assert lg.harmonics.size <= 30 and r[-5:].max() < 1.5


def test_shaped_amplitudes():
    ms = multisine(f_min=10, f_max=100, rms=1.0, period=1.0, amplitudes=lambda f: f)
    np.testing.assert_allclose(ms.amplitudes / ms.amplitudes[0], ms.frequencies / 10.0)
    assert ms.rms == pytest.approx(1.0)


def test_tapered_chirp_starts_and_ends_at_the_offset():
    ch = log_chirp(f0=10.0, f1=1000.0, duration=0.5, amplitude=1.0, offset=2.0, taper=0.05)
    v, vd, vdd = ch.evaluate(np.array([0.0, 0.5, 0.7, -0.1]))
    np.testing.assert_allclose(v, 2.0, atol=1e-12)
    np.testing.assert_allclose(vd[[2, 3]], 0.0)
    mid = ch(np.linspace(0.1, 0.4, 10001))
    assert np.max(mid) == pytest.approx(3.0, abs=1e-3)
    # instantaneous frequency is exponential: f(t) = f0 (f1/f0)^(t/T)
    _, w, _ = ch._phase(np.array([0.25]))
    assert w[0] / (2 * np.pi) == pytest.approx(100.0)


def test_bad_arguments():
    with pytest.raises(ParameterError, match="phases"):
        multisine(f_min=1, f_max=10, rms=1, period=1, phases="flat")
    with pytest.raises(ParameterError, match="n_lines"):
        multisine(f_min=1, f_max=10, rms=1, period=1, spacing="log")
    with pytest.raises(ParameterError, match="taper"):
        ps.Chirp(amplitude=1, f0=1, f1=2, duration=1, taper=0.7)
    with pytest.raises(ParameterError, match="no frequency line"):
        multisine(f_min=0.1, f_max=0.2, rms=1, period=1)


def test_period_samples_by_fft_equal_direct_evaluation():
    ms = multisine(f_min=5, f_max=3000, rms=0.3, period=0.1, offset=1.0, phases="schroeder", lines="random-odd")
    n = 2000
    np.testing.assert_allclose(ms.period_samples(n), ms(np.arange(n) * ms.period / n), atol=1e-12)
    with pytest.raises(ParameterError, match="cannot carry"):
        ms.period_samples(500)


def test_fast_evaluation_on_a_sampling_grid_equals_the_sum_of_sines():
    ms = multisine(f_min=5, f_max=3000, rms=0.3, period=0.1, offset=1.0, seed=2)
    t = np.arange(5000) / 20e3 + 0.05          # on the grid, not starting at 0
    fast = ms.evaluate(t)
    slow = ps.Sines.evaluate(ms, t)          # the line-by-line sum of the parent class
    for a, b in zip(fast, slow):
        np.testing.assert_allclose(a, b, atol=1e-9 * np.max(np.abs(b)))
