"""FRF estimation against python-control on simulated LTI systems, and the digital twin's
resonances from a broadband record."""

import math

import control as ct
import numpy as np
import pytest

import piezostage as ps
from piezostage.analysis import estimate_frf, find_resonances, linearize
from piezostage.errors import DataError, ParameterError
from piezostage.signals import FRFExcitation, multisine

FS = 10e3


@pytest.fixture(scope="module")
def lti():
    """a lightly damped resonance at 1.2 kHz (zeta 0.03) behind a 2 kHz first-order lag, sampled with
    ZOH at 10 kHz"""
    w = 2 * np.pi * 1200.0
    G = ct.tf([2 * w * w], [1, 2 * 0.03 * w, w * w]) * ct.tf([1], [1 / (2 * np.pi * 2e3), 1])
    return ct.c2d(G, 1 / FS, "zoh")


def _ref(G, f):
    return ct.frequency_response(G, 2 * np.pi * f).complex.ravel()


def _errors(frf, G, mask):
    r = frf.H[mask] / _ref(G, frf.f[mask])
    return np.abs(20 * np.log10(np.abs(r))), np.abs(np.degrees(np.angle(r)))


def test_h1_welch_matches_python_control_where_coherent(lti):
    rng = np.random.default_rng(0)
    n = 2 ** 17
    u = rng.standard_normal(n)
    y = ct.forced_response(lti, T=np.arange(n) / FS, U=u).outputs + 0.2 * rng.standard_normal(n)
    frf = estimate_frf(u, y, fs=FS, nperseg=2048)
    assert frf.method == "h1-welch" and frf.n_averages == 127
    ok = frf.coherence > 0.95
    assert 0.3 < ok.mean() < 0.95                     # the noise makes part of the band incoherent
    db, deg = _errors(frf, lti, ok)
    assert db.max() < 0.5 and deg.max() < 3.0
    # where the system has rolled off into the noise the estimate is poor, and the coherence says so
    assert np.median(frf.coherence[frf.f > 4000]) < 0.5


def test_periodic_estimate_is_exact_and_removes_a_transient(lti):
    ms = multisine(f_min=5.0, f_max=4000.0, rms=1.0, period=0.2, phases="schroeder")
    P = int(0.2 * FS)
    t = np.arange(6 * P) / FS
    u = ms(t)
    y = ct.forced_response(lti, T=t, U=u).outputs          # starts from rest: a start-up transient
    frf = estimate_frf(u, y, fs=FS)
    assert frf.method == "h1-periodic" and frf.f.size == ms.harmonics.size
    np.testing.assert_allclose(frf.H, _ref(lti, frf.f), rtol=1e-7)
    assert np.all(frf.coherence > 0.999)
    # a slow drift of the output (an operating point that relaxes) leaks into every line of a plain
    # per-period average; the transient removal takes it out
    drift = 2.0 * np.exp(-t / 0.3)
    frf_d = estimate_frf(u, y + drift, fs=FS)
    db, deg = _errors(frf_d, lti, np.ones(frf_d.f.size, dtype=bool))
    assert db[1:].max() < 0.05 and deg[1:].max() < 0.3 and db[0] < 1.0   # the lowest line sits on the drift's peak
    three = estimate_frf(u[3 * P:], (y + drift)[3 * P:], fs=FS)     # 3 periods: no transient removal
    db3, _ = _errors(three, lti, np.ones(three.f.size, dtype=bool))
    assert db3[1:].max() > 10 * db[1:].max()


def test_lpm_suppresses_the_leakage_of_a_short_record(lti):
    rng = np.random.default_rng(3)
    n = 4096
    u = rng.standard_normal(n)
    y = ct.forced_response(lti, T=np.arange(n) / FS, U=u).outputs + 1e-4 * rng.standard_normal(n)
    lpm = estimate_frf(u, y, fs=FS, method="lpm")
    ok = lpm.coherence > 0.95
    db, deg = _errors(lpm, lti, ok)
    # one realisation per bin: a bin where the random input happens to be small is noisier, so the
    # bound holds for most, not all, bins (Welch averages that away at the price of resolution)
    assert ok.mean() > 0.9 and np.median(db) < 0.05 and np.percentile(db, 95) < 0.5 and np.percentile(deg, 95) < 3.0
    welch = estimate_frf(u, y, fs=FS, nperseg=256)          # the same record, windowed and averaged
    dbw, _ = _errors(welch, lti, welch.coherence > 0.95)
    assert np.median(dbw) > 3 * np.median(db)


def test_bad_input():
    with pytest.raises(DataError, match="constant"):
        estimate_frf(np.ones(100), np.zeros(100), fs=1e3)
    with pytest.raises(ParameterError, match="one length"):
        estimate_frf(np.ones(100), np.zeros(90), fs=1e3)
    with pytest.raises(ParameterError, match="method"):
        estimate_frf(np.arange(100.0), np.zeros(100), fs=1e3, method="h2")
    with pytest.raises(DataError, match="periods"):
        estimate_frf(np.arange(100.0), np.zeros(100), fs=1e3, period=80)


@pytest.fixture(scope="module")
def twin_record(twin):
    """the twin (noise, ADC/DAC, delay, lags, second mode, mismatch) about 2 V: bias ramp, hysteresis
    erasure, then 8 periods of a 3 mV RMS Schroeder multisine 5 Hz - 6 kHz"""
    fs = 20e3
    ms = multisine(f_min=5, f_max=6000, rms=0.003, period=0.2, offset=2.0, phases="schroeder",
                   crest_iterations=30, fs=fs)
    ex = FRFExcitation(ms, ramp=0.02, erase=0.8, erase_time=0.1, erase_frequency=300.0)
    return ps.simulate(twin, excitation=ex, duration=ex.start + 8 * 0.2, fs=fs, seed=3), ex


def test_twin_resonances_from_a_broadband_record(twin, twin_record):
    res, ex = twin_record
    fs = res.fs
    frf = estimate_frf(res.u[:, 0], res.y[:, 0], fs=fs)
    assert frf.method == "h1-periodic" and frf.n_averages == 7
    x0 = float(np.mean(res.y[int(ex.start * fs):, 0]))
    model = linearize(twin, true=True, x0=x0, delay_samples=0).modes()     # the simulated plant, linearised
    found = find_resonances(frf)
    first = min(found, key=lambda r: abs(r.f_hz - model[0]["f_hz"]))
    assert abs(first.f_hz / model[0]["f_hz"] - 1) < 0.01
    assert abs(first.zeta / model[0]["zeta"] - 1) < 0.10
    assert any(abs(r.f_hz - 4200.0) < 0.01 * 4200.0 for r in found)      # the unmodelled second mode
    assert len(found) == 2
    # and the measured FRF follows the linearised twin where it is coherent, below the second mode
    lp = linearize(twin, true=True, x0=x0, delay_samples=0)
    ok = (frf.coherence > 0.95) & (frf.f < 3000)
    r = frf.H[ok] / lp.discrete_response(frf.f[ok], fs)
    # (the twin's hysteresis adds a little loss: about half a degree of lag at low frequencies)
    assert np.median(np.abs(20 * np.log10(np.abs(r)))) < 0.15 and np.median(np.abs(np.angle(r, deg=True))) < 1.5


def test_resonance_fit_recovers_an_exact_mode():
    from piezostage.analysis import FRF

    f = np.linspace(900, 1300, 161)
    s = 2j * np.pi * f
    wn, z = 2 * np.pi * 1111.0, 0.021
    H = 3.0 * wn ** 2 / (s * s + 2 * z * wn * s + wn * wn) * np.exp(-s * 7e-5)      # with a dead time
    frf = FRF(f=f, H=H, coherence=np.ones_like(f), method="exact", n_averages=1, resolution=2.5, fs=20e3)
    (r,) = find_resonances(frf)
    assert r.f_hz == pytest.approx(1111.0, rel=1e-4) and r.zeta == pytest.approx(0.021, rel=0.01)
    assert math.isfinite(r.fit_error) and r.fit_error < 0.01


def test_a_measured_input_that_repeats_to_its_noise_needs_the_period(lti):
    ms = multisine(f_min=5.0, f_max=4000.0, rms=1.0, period=0.2, phases="schroeder")
    t = np.arange(6 * 2000) / FS
    u = ms(t)
    y = ct.forced_response(lti, T=t, U=u).outputs
    un = u + 1e-3 * np.random.default_rng(5).standard_normal(u.size)       # a measured input: ADC noise
    assert estimate_frf(un, y, fs=FS).method == "h1-welch"                 # no exact repetition: Welch
    frf = estimate_frf(un, y, fs=FS, period=2000)
    assert frf.method == "h1-periodic" and frf.f.size == ms.harmonics.size
    np.testing.assert_allclose(frf.H, _ref(lti, frf.f), rtol=5e-3)
