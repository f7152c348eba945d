"""Interpolation onto the integration grid: exact for periodic band-limited inputs (FFT), accurate in
band otherwise (windowed sinc), and the hold conventions."""

import numpy as np
import pytest

from piezostage.identification import upsample
from piezostage.identification import detect_period, estimate_noise


def test_fft_is_exact_for_periodic_band_limited():
    n, f = 64, 5
    k = np.arange(n)
    u = np.sin(2 * np.pi * f * k / n) + 0.3 * np.cos(2 * np.pi * 11 * k / n)
    fine = upsample(u, 8, method="fft")
    tf = np.arange(fine.size) / 8
    exact = np.sin(2 * np.pi * f * tf / n) + 0.3 * np.cos(2 * np.pi * 11 * tf / n)
    np.testing.assert_allclose(fine, exact, atol=1e-12)


def test_sinc_accurate_in_band_and_keeps_samples():
    n = 2000
    k = np.arange(n)
    u = np.sin(2 * np.pi * 0.05 * k) + 0.5 * np.sin(2 * np.pi * 0.2 * k + 1.0)  # up to 0.4 of Nyquist
    fine = upsample(u, 10, method="sinc")
    tf = np.arange(fine.size) / 10
    exact = np.sin(2 * np.pi * 0.05 * tf) + 0.5 * np.sin(2 * np.pi * 0.2 * tf + 1.0)
    inner = slice(300, -300)
    assert np.max(np.abs(fine - exact)[inner]) < 1e-3
    np.testing.assert_array_equal(fine[::10], u)
    lin = upsample(u, 10, method="linear")
    assert np.max(np.abs(lin - exact)[inner]) > 10 * np.max(np.abs(fine - exact)[inner])


@pytest.mark.parametrize("band", [0.1, 0.5, 0.8])
def test_sinc_matches_a_band_limited_generator(band):
    """a band-limited generator (30 random sines below ``band`` of the Nyquist rate, known at the
    samples only): the interpolation is within 1e-7 of the signal's RMS more than 100 samples from the
    ends (the Kaiser-8 filter used before: 4e-5), and far better than linear interpolation"""
    fs, n, f = 750.0, 6000, 40
    rng = np.random.default_rng(7)
    fr = rng.uniform(0.02, band, 30) * fs / 2
    ph = rng.uniform(0, 2 * np.pi, 30)

    def g(t):
        return np.sum(np.sin(2 * np.pi * fr[:, None] * t[None, :] + ph[:, None]), axis=0)

    exact = g(np.arange(f * (n - 1) + 1) / (f * fs))
    fine = upsample(g(np.arange(n) / fs), f, method="sinc")
    inner = slice(100 * f, -100 * f)
    rel = np.sqrt(np.mean((fine - exact)[inner] ** 2)) / np.std(exact)
    assert rel < 1e-7
    lin = upsample(g(np.arange(n) / fs), f, method="linear")
    assert np.sqrt(np.mean((lin - exact)[inner] ** 2)) / np.std(exact) > 1e3 * rel


def test_zoh_and_validation():
    assert upsample([1.0, 2.0, 3.0], 2, method="zoh").tolist() == [1.0, 1.0, 2.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="method"):
        upsample([1.0, 2.0], 2, method="cubic-ish")


def test_period_detection_and_noise_estimate():
    rng = np.random.default_rng(0)
    P = 200
    u = np.tile(np.sin(2 * np.pi * np.arange(P) / P), 6)
    assert detect_period(u) == P
    assert detect_period(u + 1e-3 * rng.standard_normal(u.size)) is None
    y = 1e-5 * np.tile(np.sin(2 * np.pi * np.arange(P) / P), 6) + 2e-9 * rng.standard_normal(u.size)
    assert estimate_noise(y, P) == pytest.approx(2e-9, rel=0.1)
    assert estimate_noise(y) == pytest.approx(2e-9, rel=0.15)
