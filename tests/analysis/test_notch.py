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
