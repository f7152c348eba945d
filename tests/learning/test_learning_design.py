"""design_aismc(purpose="learning"): the AISMC shaped to pass less sensor noise when a learned
feedforward does the tracking (issue 12); it keeps the tracking design's bandwidth, passes less noise
to the true displacement (linearised T and measured), and learning on it converges."""

import math

import numpy as np
import pytest

import piezostage as ps
from piezostage import learning as L
from piezostage.analysis import loop_analysis
from piezostage.controllers import design as D

FS = 20e3


@pytest.fixture(scope="module")
def designs():
    twin = ps.digital_twin()
    return twin, ps.design_aismc(twin, fs=FS), ps.design_aismc(twin, fs=FS, purpose="learning")


def test_learning_design_keeps_the_tracking_bandwidth_and_damps_the_loop(designs):
    twin, track, learn = designs
    assert track.purpose == "tracking" and learn.purpose == "learning" and learn.variant == "robust"
    # the tracking design's bandwidth, layer gain and observer pole; the shaping of the module docstring
    assert learn.f_n == track.f_n and learn.a == track.a and learn.p_o == track.p_o
    assert learn.zeta == D.LEARNING_ZETA > track.zeta
    tau = D.design_model(twin, FS).tau_loop
    assert learn.lag_compensation == pytest.approx(D.LEARNING_LAG_FRACTION * tau)
    assert learn.l0 == pytest.approx(D.LEARNING_RHO_L * learn.model.m * learn.a ** 2 / (4 * learn.model.beta0))
    assert ps.AISMCGains.from_dict(learn.to_dict()) == learn
    # a value the user gives stands
    assert ps.design_aismc(twin, fs=FS, purpose="learning", auto=False, zeta=0.9).zeta == 0.9


def _noise_gain(gains, twin):
    """RMS of |T| over the Nyquist band and its peak: the complementary sensitivity through which white
    sensor noise reaches the plant (the twin's true plant, linearised)"""
    la = loop_analysis(ps.AISMC(gains), twin, y0=20e-6, true=True)
    f = np.linspace(1.0, FS / 2, 4000)
    Lf = la.controller.frequency_response(f) * la.plant.discrete_response(f, FS)
    T = np.abs(Lf / (1 + Lf))
    return float(np.sqrt(np.mean(T ** 2))), float(T.max()), float(T[(f > 200) & (f < 600)].max())


def test_learning_design_passes_less_sensor_noise(designs):
    twin, track, learn = designs
    rms_t, peak_t, mid_t = _noise_gain(track, twin)
    rms_l, peak_l, mid_l = _noise_gain(learn, twin)
    assert rms_l < 0.8 * rms_t and peak_l < peak_t and mid_l < 0.8 * mid_t
    # measured on the full twin: the part of the true error that changes with the noise draw (multi,
    # periods 3-4 of a trial, 3 draws)
    one = L.reference_period(ps.multi_reference(), FS)

    def spread(g):
        ex = np.array([L.TwinTrials(twin, ps.AISMC(g), seed=40 + s).run_trial(one, cycles=4).x[2 * one.size:]
                       for s in range(3)])
        return math.sqrt(float(np.mean((ex - ex.mean(axis=0)) ** 2)) * 3 / 2)

    assert spread(learn) < 0.9 * spread(track)


def test_learning_converges_on_the_learning_design(designs):
    twin, _, learn = designs
    ctrl = ps.AISMC(learn)
    res = L.learn(L.TwinTrials(twin, ctrl), ps.multi_reference(), trials=3,
                  response=L.closed_loop_response(ctrl, twin, y0=20e-6),
                  options=L.ILCOptions(gain=1.0, gain_min=0.1, q_cutoff=600.0, sensor_bandwidth=10e3, periods=5, settle=3))
    e = res.column("e_rms_permille")
    assert res.rho < 0.1
    assert e[0] > 0.3 and e[3] < e[0] / 10


def test_purpose_is_checked():
    twin = ps.digital_twin()
    with pytest.raises(ps.ParameterError, match="purpose"):
        ps.design_aismc(twin, purpose="imaging", auto=False)
    with pytest.raises(ps.ParameterError, match="robust design"):
        ps.design_aismc(twin, purpose="learning", variant="as-written")
    g = ps.design_aismc(twin, auto=False)
    with pytest.raises(ps.ParameterError, match="purpose"):
        g.replace(purpose="imaging")
