"""Iterative learning control: the error falls trial by trial on the twin, under any controller;
the learned feedforward replays in simulate(); the learning law's pieces against closed forms."""

import numpy as np
import pytest

import piezostage as ps
from piezostage import learning as L
from piezostage.errors import DataError, ParameterError
from piezostage.learning.periodic import apply_response, first_order_lag, harmonics, spectral_derivatives

FS = 20e3


@pytest.fixture(scope="module")
def pid_loop():
    twin = ps.digital_twin()
    ctrl = ps.PID(ps.design_pid(twin, fs=FS, kd=0.0, notch=False))   # METHOD B1: a servo with much to learn
    return twin, ctrl, L.closed_loop_response(ctrl, twin, y0=20e-6)


def test_model_inverse_learning_falls_trial_by_trial(pid_loop):
    twin, ctrl, T = pid_loop
    ref = ps.sine_reference(20.0)
    res = L.learn(L.TwinTrials(twin, ctrl), ref, trials=4, response=T,
                  options=L.ILCOptions(gain=1.0, sensor_bandwidth=10e3))
    e = res.column("e_rms_permille")
    assert res.rho is not None and res.rho < 0.1
    assert len(res.table) == 5 and res.table[0]["trial"] == 0
    assert np.all(np.diff(e[:3]) < 0) and e[-1] < e[0] / 50
    assert res.feedforward.n == 1000 and res.feedforward.fs == FS
    assert res.best.info["trials"] <= 4


def test_phase_lead_learning_needs_no_model(pid_loop):
    twin, ctrl, T = pid_loop
    ref = ps.sine_reference(20.0)
    opts = L.ILCOptions(method="phase-lead", gain=0.5, lead=2, q_cutoff=300.0)
    ilc = L.ILC(L.reference_period(ref, FS), FS, opts)
    assert ilc.rho is None
    assert L.ILC(L.reference_period(ref, FS), FS, opts, response=T).rho < 1.0   # the model's verdict, before any trial
    res = L.learn(L.TwinTrials(twin, ctrl), ref, trials=8, options=opts)
    e = res.column("e_rms_permille")
    assert e[-1] < e[0] / 10


def test_learned_feedforward_replays_in_simulate(pid_loop, tmp_path):
    twin, ctrl, T = pid_loop
    ref = ps.sine_reference(20.0)
    res = L.learn(L.TwinTrials(twin, ctrl, seed=7), ref, trials=2, response=T, options=L.ILCOptions(gain=1.0))
    path = res.feedforward.save(tmp_path / "ff.npz")
    ff = L.load_feedforward(path)
    np.testing.assert_array_equal(ff.values, res.feedforward.values)
    assert ff.info["options"]["gain"] == 1.0
    sim = ps.simulate(twin, controller=ctrl, reference=ref, duration=0.15, fs=FS, seed=7 + 2, feedforward=ff)
    r0 = ref(sim.t)
    e_sim = np.sqrt(np.mean((sim.x[1000:, 0] - r0[1000:]) ** 2)) / np.ptp(r0) * 1e3
    assert e_sim == pytest.approx(res.table[-1]["e_rms_permille"], rel=1e-2)
    plain = ps.simulate(twin, controller=ctrl, reference=ref, duration=0.15, fs=FS, seed=9)
    assert np.sqrt(np.mean((plain.x[1000:, 0] - r0[1000:]) ** 2)) / np.ptp(r0) * 1e3 > 20 * e_sim
    with pytest.raises(ParameterError, match="learned at"):
        ps.simulate(twin, controller=ps.PID(ps.design_pid(twin, fs=10e3)), reference=ref, duration=0.1, fs=10e3,
                    feedforward=ff)
    with pytest.raises(ParameterError, match="closed loop"):
        ps.simulate(twin, excitation=1.0, duration=0.01, feedforward=ff)


def test_feedforward_file_errors(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        L.load_feedforward(tmp_path / "none.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(DataError, match="not a piezostage feedforward"):
        L.load_feedforward(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(DataError, match="cannot read"):
        L.load_feedforward(tmp_path / "junk.npz")
    with pytest.raises(ParameterError, match="values"):
        L.Feedforward(values=np.array([0.0, np.nan]), fs=FS)


def test_options_and_inputs_are_checked():
    r = L.reference_period(ps.sine_reference(20.0), FS)
    for kw, msg in (({"gain": 0.0}, "gain"), ({"method": "magic"}, "method"), ({"q_cutoff": -1}, "q_cutoff"),
                    ({"settle": 3, "periods": 3}, "settle"), ({"gain": 0.5, "gain_min": 0.9}, "gain_min")):
        with pytest.raises(ParameterError, match=msg):
            L.ILCOptions(**kw)
    with pytest.raises(ParameterError, match="needs the closed loop"):
        L.ILC(r, FS, L.ILCOptions())
    with pytest.raises(ParameterError, match="harmonics"):
        L.ILC(r, FS, L.ILCOptions(), response=np.ones(3))
    with pytest.raises(ParameterError, match="no period"):
        L.reference_period(ps.Step(final=1e-6, unit="m"), FS)
    with pytest.raises(ParameterError, match="whole number"):
        L.reference_period(ps.sine_reference(17.0), 1000.0 * np.pi)


def test_gain_schedule_averages():
    r = L.reference_period(ps.sine_reference(20.0), FS)
    ilc = L.ILC(r, FS, L.ILCOptions(method="phase-lead", gain=1.0, gain_min=0.2))
    assert [ilc.gain_of(j) for j in range(6)] == pytest.approx([1.0, 0.5, 1 / 3, 0.25, 0.2, 0.2])


def test_periodic_operations_are_exact():
    n, fs = 400, 20e3
    t = np.arange(n) / fs
    w = 2 * np.pi * 150.0
    x = np.sin(w * t) + 0.3 * np.cos(3 * w * t)
    d = spectral_derivatives(x, fs)
    np.testing.assert_allclose(d[:, 1], w * np.cos(w * t) - 0.9 * w * np.sin(3 * w * t), atol=1e-9 * w)
    np.testing.assert_allclose(d[:, 2], -w * w * np.sin(w * t) - 2.7 * w * w * np.cos(3 * w * t), atol=1e-9 * w * w)
    # a first-order lag at the harmonics equals its sinusoidal steady state
    S = first_order_lag(harmonics(n, fs), 1e3)
    g = 1 / (1 + 1j * 150.0 / 1e3)
    np.testing.assert_allclose(apply_response(np.sin(w * t), S), abs(g) * np.sin(w * t + np.angle(g)), atol=1e-12)
    assert np.all(first_order_lag(harmonics(n, fs), 0.0) == 1.0)


def test_feedforward_applied_to_its_reference():
    """applied(reference) is one period of the reference plus the correction, sample for sample"""
    ref = ps.sine_reference(20.0)
    one = L.reference_period(ref, FS)
    ff = L.Feedforward(values=1e-9 * np.cos(2 * np.pi * np.arange(one.size) / one.size), fs=FS)
    np.testing.assert_array_equal(ff.applied(ref), one + ff.values)
    np.testing.assert_array_equal(ff.applied(one), one + ff.values)
    with pytest.raises(ParameterError, match="samples per period"):
        ff.applied(ps.sine_reference(50.0))
    with pytest.raises(ParameterError, match="reference"):
        ff.applied(np.array([0.0, np.inf]))
