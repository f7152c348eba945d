"""The discrete PID (B1 structure): feedforward, anti-windup, derived reference derivatives."""

import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import ParameterError
from piezostage.models import StageParams


def test_feedforward_is_the_inverse_linear_model():
    p = StageParams()
    ctrl = ps.PID(ps.PIDGains(fs=20e3, feedforward=p))
    r, rd, rdd = 20e-6, 1e-3, 2.0
    u = ctrl.step(r, r, rd, rdd)  # zero error: output is the feedforward alone
    expected = (p.m * rdd + p.c * rd + p.k * r + float(p.Psi(r))) / p.g_u
    assert u == pytest.approx(expected, rel=1e-12)


def test_integral_anti_windup():
    g = ps.PIDGains(fs=1e3, ki=1e6, u_max=1.0)
    ctrl = ps.PID(g)
    for _ in range(200):
        u = ctrl.step(0.0, 1e-3)  # e = 1e-3 m: saturates quickly
    assert u == 1.0
    held = ctrl.monitor("integral")
    # conditional integration: the integral stopped growing once the output saturated
    assert held <= 1.0 / 1e6 + 2e-3 / 1e3
    free = ps.PID(g.__class__(fs=1e3, ki=1e6, u_max=1.0, anti_windup=False))
    for _ in range(200):
        free.step(0.0, 1e-3)
    assert free.monitor("integral") == pytest.approx(200 * 1e-3 / 1e3)


def test_derived_reference_derivatives():
    p = StageParams()
    ref = ps.sine_reference(10.0)
    a = ps.PID(ps.PIDGains(fs=20e3, feedforward=p))
    b = ps.PID(ps.PIDGains(fs=20e3, feedforward=p))
    rr = ref.sample(400, 1 / 20e3)
    ua = np.array([a.step(rr[k, 0], *rr[k]) for k in range(400)])
    ub = np.array([b.step(rr[k, 0], rr[k, 0]) for k in range(400)])
    # after two samples the backward differences track the analytic derivatives closely
    assert np.max(np.abs(ua[5:] - ub[5:])) < 0.01 * np.max(np.abs(ua))


def test_nonfinite_measurement_holds_last_output():
    ctrl = ps.PID(ps.PIDGains(fs=20e3, ki=2e7, u_safe=0.5))
    assert ctrl.step(math.nan, 1e-6) == 0.5
    u1 = ctrl.step(0.0, 1e-6)
    assert ctrl.step(math.inf, 1e-6) == u1
    ctrl.reset()
    assert ctrl.step(math.nan, 1e-6) == 0.5


def test_pid_gains_validation():
    with pytest.raises(ParameterError, match="fs"):
        ps.PIDGains(fs=-1.0)
    with pytest.raises(ParameterError, match="u_safe"):
        ps.PIDGains(fs=1e3, u_safe=9.0)
    with pytest.raises(ParameterError, match="gains"):
        ps.PID({"ki": 1.0})
    assert isinstance(ps.PID(ps.PIDGains(fs=1e3)), ps.Controller)


def test_pid_closed_loop_tracks_on_the_twin():
    ctrl = ps.PID(ps.PIDGains(fs=20e3, ki=2.0e7, feedforward=StageParams()))
    res = ps.simulate(ps.digital_twin(), controller=ctrl, reference=ps.sine_reference(1.0), duration=1.5)
    w = res.window(0.5)
    e = res.error[w, 0]
    rng = np.ptp(res.r[w, 0])
    e_rms = np.sqrt(np.mean(e**2)) / rng * 1000
    assert 0.3 < e_rms < 10.0  # METHOD §6.6: B1 about 2.3 per mille at 1 Hz
