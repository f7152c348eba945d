"""The secant model update: the inverse's response refined from the trials where they measure it."""

from types import SimpleNamespace

import numpy as np
import pytest

import piezostage as ps
from piezostage import learning as L
from piezostage.errors import ParameterError
from piezostage.learning.ilc import _harmonic_noise
from piezostage.learning.periodic import apply_response, harmonics

FS = 20e3


class LinearLoop:
    """a linear periodic loop y = T_true r + noise (a stand-in stage with a known true response)"""

    def __init__(self, T_true, noise=0.0, seed=0):
        self.T_true, self.noise, self.fs = T_true, noise, FS
        self.rng = np.random.default_rng(seed)

    def run_trial(self, values, *, cycles, unit="m"):
        y = np.tile(apply_response(values, self.T_true(harmonics(values.size, FS))), cycles)
        return SimpleNamespace(y=y + self.noise * self.rng.standard_normal(y.size), fs=FS)


def model(f):
    return 1.0 / (1.0 + 1j * f / 300.0)


def truth(f):   # 1.8x the model's gain and 50 degrees more lag above 100 Hz: the fixed inverse converges slowly
    return model(f) * np.where(f > 100.0, 1.8 * np.exp(-1j * np.radians(50.0)), 1.0)


def test_secant_measures_the_true_response_and_converges_faster():
    ref = ps.raster_reference(50.0, range=30e-6).fast
    opts = dict(gain=1.0, q_cutoff=1500.0, periods=3, settle=0)
    fixed = L.learn(LinearLoop(truth, noise=1e-10), ref, trials=6, response=model, options=L.ILCOptions(**opts))
    sec = L.learn(LinearLoop(truth, noise=1e-10), ref, trials=6, response=model,
                  options=L.ILCOptions(model_update="secant", **opts))
    e_fixed, e_sec = fixed.column("e_measured_rms_nm"), sec.column("e_measured_rms_nm")
    assert e_sec[-1] < e_fixed[-1] / 20
    # what it learned: the true response at the harmonics the trials excited
    ilc = L.ILC(L.reference_period(ref, FS), FS, L.ILCOptions(model_update="secant", **opts), model)
    loop = LinearLoop(truth, noise=1e-10)
    delta = np.zeros(ilc.n)
    for _ in range(2):   # the second update measures the first trial-to-trial change
        ys = loop.run_trial(ilc.r + delta, cycles=3).y.reshape(3, ilc.n)
        delta = ilc.update(delta, ilc.target - ys.mean(axis=0), _harmonic_noise(ys))
    k = ilc.updated
    assert k.sum() >= 10 and not k[0]
    # exact where the change stands far above the noise (the raster's first odd harmonics), within
    # about 1/snr where it barely passes the gate
    strong = k & (ilc.f < 800.0)
    assert strong.sum() >= 8
    np.testing.assert_allclose(ilc.T[strong], truth(ilc.f[strong]), rtol=1e-3)
    np.testing.assert_allclose(ilc.T[k], truth(ilc.f[k]), rtol=1 / ilc.options.snr)
    np.testing.assert_array_equal(ilc.T[~k], model(ilc.f[~k]))


def test_secant_keeps_the_model_where_the_data_are_noise():
    """only noise changes between the trials at harmonics the reference does not excite: nothing there is replaced"""
    ref = ps.sine_reference(50.0)
    ilc = L.ILC(L.reference_period(ref, FS), FS, L.ILCOptions(model_update="secant", periods=4, settle=0), model)
    loop = LinearLoop(model, noise=2e-9, seed=3)
    delta = np.zeros(ilc.n)
    for _ in range(4):
        ys = loop.run_trial(ilc.r + delta, cycles=4).y.reshape(4, ilc.n)
        delta = ilc.update(delta, ilc.target - ys.mean(axis=0), _harmonic_noise(ys))
    assert ilc.updated[np.argmin(np.abs(ilc.f - 50.0))]   # the excited harmonic
    assert ilc.updated.sum() == 1


def test_secant_options_are_checked():
    r = L.reference_period(ps.sine_reference(20.0), FS)
    with pytest.raises(ParameterError, match="method='inverse'"):
        L.ILCOptions(model_update="secant", method="phase-lead")
    with pytest.raises(ParameterError, match=">= 2 learning periods"):
        L.ILCOptions(model_update="secant", periods=3, settle=2)
    with pytest.raises(ParameterError, match="model_update"):
        L.ILCOptions(model_update="online")
    with pytest.raises(ParameterError, match="trust"):
        L.ILCOptions(trust=0.5)
    ilc = L.ILC(r, FS, L.ILCOptions(model_update="secant"), model)
    with pytest.raises(ParameterError, match="noise="):
        ilc.update(np.zeros(r.size), np.zeros(r.size))


def test_secant_learns_the_pid_raster_on_the_twin():
    """the METHOD B1 PID on a 50 Hz raster: the linearisation is off near the moved resonance and at
    large signal; refined from the trials the image error falls >= 2x lower than with the fixed model"""
    twin = ps.digital_twin()
    ras = ps.raster_reference(50.0, range=30e-6)
    ctrl = ps.PID(ps.design_pid(twin, fs=FS, kd=0.0, notch=False))
    T = L.closed_loop_response(ctrl, twin, y0=float(L.reference_period(ras.fast, FS).mean()))
    out = {}
    for mu in ("fixed", "secant"):
        res = L.learn(L.TwinTrials(twin, ctrl), ras.fast, trials=10, response=T,
                      metrics=lambda t, r, x: ras.metrics(t, x, r=r),
                      options=L.ILCOptions(gain=1.0, q_cutoff=1500.0, sensor_bandwidth=10e3, periods=12, settle=10,
                                           model_update=mu))
        out[mu] = res.column("image_e_rms_permille")[-1]
    assert out["secant"] < out["fixed"] / 2
