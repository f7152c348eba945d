"""Notch filters: the pre-warped biquad, automatic design from the FRF or the model, and the
notch inside the AISMC's linearised loop."""

import math

import control as ct
import numpy as np
import pytest

import piezostage as ps
from piezostage.analysis import (apply_notch, design_inverse_notch, design_notch, linearize, linearize_controller,
                                 notches_for)
from piezostage.controllers.aismc import _notch_coefficients
from piezostage.errors import ParameterError


def test_prewarped_biquad():
    n = design_notch(4200.0, fs=20e3, width=0.4)
    f = np.array([1e-3, 4200.0, 9999.0])
    H = n.frequency_response(f)
    assert abs(H[0]) == pytest.approx(1.0, abs=1e-9) and abs(H[1]) < 1e-12      # exactly at f after pre-warping
    assert n.kind == "notch" and n.depth_db == -math.inf and n.q == pytest.approx(2.5)
    # the same coefficients as the AISMC kernel's notch on y
    np.testing.assert_allclose(n.coefficients(), _notch_coefficients(4200.0, n.q, 20e3), rtol=1e-12)
    # the model-inverting notch: depth zeta_z / zeta_p, continuous form as python-control's c2d (tustin, prewarp)
    m = design_notch(1063.0, fs=20e3, zeta=0.03, depth_db=-20.0)
    assert 20 * math.log10(abs(m.frequency_response(np.array([1063.0]))[0])) == pytest.approx(-20.0, abs=1e-9)
    ref = ct.c2d(m.continuous(), 1 / 20e3, "tustin", prewarp_frequency=2 * math.pi * 1063.0)
    z = np.exp(2j * np.pi * np.array([100.0, 1063.0, 3000.0]) / 20e3)
    np.testing.assert_allclose(m.frequency_response(np.array([100.0, 1063.0, 3000.0])), np.asarray(ref(z)).ravel(),
                               rtol=1e-9)
    inv = design_inverse_notch(3900.0, fs=20e3, zeta=0.02, zeta_zero=0.4)
    assert inv.kind == "inverse-notch" and inv.depth_db == pytest.approx(20 * math.log10(20.0))
    with pytest.raises(ParameterError, match="zeta_pole > zeta"):
        design_notch(1000.0, fs=20e3, zeta=0.3, zeta_pole=0.2)
    with pytest.raises(ParameterError, match="f_hz"):
        design_notch(12e3, fs=20e3)


def test_automatic_design_from_the_model_and_from_an_frf(twin):
    lp = linearize(twin)
    notches = notches_for(lp.modes(), fs=20e3, f_min=2000.0)
    assert [round(n.f_hz) for n in notches] == [4200]
    from piezostage.analysis import Resonance

    res = [Resonance(f_hz=1063.4, zeta=0.031, peak_hz=1065.0, peak_db=43.0, band_hz=(1000.0, 1100.0), n_points=23,
                     fit_error=0.005),
           Resonance(f_hz=4207.9, zeta=0.0082, peak_hz=4205.0, peak_db=10.0, band_hz=(4150.0, 4250.0), n_points=16,
                     fit_error=0.07)]
    inv = notches_for(res, fs=20e3, style="inverting", depth_db=-30.0)
    assert [n.zeta_zero for n in inv] == [0.031, 0.0082]
    assert inv[1].depth_db == pytest.approx(-30.0)


def test_notch_in_the_aismc_multiplies_its_feedback(twin):
    g = ps.design_aismc(twin)
    n = design_notch(4200.0, fs=g.fs, width=0.5)
    gn = apply_notch(g, n)
    assert gn.notch_freq == 4200.0 and gn.notch_q == pytest.approx(2.0)
    plant = linearize(twin, true=True, x0=20e-6)
    K = linearize_controller(ps.AISMC(g), plant)
    Kn = linearize_controller(ps.AISMC(gn), plant)
    f = np.geomspace(10.0, 9000.0, 50)
    # the notch filters y before everything else: K_notched = K N
    np.testing.assert_allclose(Kn.frequency_response(f), K.frequency_response(f) * n.frequency_response(f), rtol=1e-5)
    with pytest.raises(ParameterError, match="ideal notch"):
        apply_notch(g, design_notch(4200.0, fs=g.fs, zeta=0.01, depth_db=-20))
    with pytest.raises(ParameterError, match="has no notch"):
        apply_notch(ps.SMCGains(fs=20e3, model=twin.x, lambda1=1.0, lambda0=1.0, K=1.0, phi=1.0, observer_pole=1e3), n)


def test_pid_notch_at_the_first_resonance_multiplies_its_feedback_and_buys_gain_margin(twin):
    plant = linearize(twin, true=True, x0=20e-6)
    mode = plant.modes()[0]
    g = ps.design_pid(twin, kd=0.0, notch=False)   # METHOD B1 as written: no notch of its own
    n = notches_for([mode], fs=g.fs, style="inverting", depth_db=-20.0)[0]
    gn = apply_notch(g, n)
    assert (gn.notch_freq, gn.notch_zeta) == (n.f_hz, mode["zeta"]) and gn.notch_q == pytest.approx(n.q)
    K = linearize_controller(ps.PID(g), plant)
    Kn = linearize_controller(ps.PID(gn), plant)
    assert Kn.exact and Kn.n_states == K.n_states + 2
    f = np.geomspace(1.0, 9000.0, 60)
    np.testing.assert_allclose(Kn.frequency_response(f), K.frequency_response(f) * n.frequency_response(f), rtol=1e-6)
    from piezostage.analysis import loop_analysis

    plain, notched = loop_analysis(ps.PID(g), twin, true=True), loop_analysis(ps.PID(gn), twin, true=True)
    # the model-inverting notch cancels the resonance that limited the integral gain
    assert notched.margins.gain_margin_db > plain.margins.gain_margin_db + 10.0
    assert abs(notched.margins.phase_margin_deg - plain.margins.phase_margin_deg) < 2.0
    # a constant measurement passes the notch unchanged (steady-state start, unit DC gain)
    c = ps.PID(gn)
    u = [c.step(20e-6, 20e-6, 0.0, 0.0) for _ in range(50)]
    assert np.ptp(u) < 1e-12


def test_what_a_notch_buys_the_pid(twin):
    # an ideal notch (width 1) at the nominal small-signal resonance lets the integral gain rise 4x
    # with the METHOD B1 constraints still met at the three stiffnesses of the hysteresis (saturated,
    # small signal, after a reversal); without it that gain is unstable at the softest of them
    from piezostage.analysis import loop_analysis

    zs = twin.x.z_sat
    branches = [linearize(twin, x0=20e-6, direction=d, z0=z) for d, z in ((1, zs), (0, 0.0), (-1, zs))]
    g = ps.design_pid(twin, kd=0.0, notch=False)   # METHOD B1 as written: no notch of its own
    hot = ps.PIDGains(fs=g.fs, ki=4 * g.ki, feedforward=g.feedforward)
    notch = design_notch(branches[1].modes()[0]["f_hz"], fs=g.fs, width=1.0)
    plain = [loop_analysis(ps.PID(hot), b, n_points=600) for b in branches]
    assert not plain[0].stable and all(p.margins.gain_margin_db < 6 for p in plain)
    for b in branches:
        m = loop_analysis(ps.PID(apply_notch(hot, notch)), b, n_points=600)
        assert m.stable and m.margins.gain_margin_db >= 6 and m.margins.phase_margin_deg >= 45
        assert m.margins.peak_sensitivity <= 2
