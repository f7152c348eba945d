"""A feedforward on the controller's output (adds_to="u", V): learned on the twin, replayed by simulate()."""

from types import SimpleNamespace

import numpy as np
import pytest

import piezostage as ps
from piezostage import learning as L
from piezostage.errors import ParameterError

FS = 20e3


@pytest.fixture(scope="module")
def pid_loop():
    twin = ps.digital_twin()
    ctrl = ps.PID(ps.design_pid(twin, fs=FS, kd=0.0, notch=False))
    return twin, ctrl, L.closed_loop_response(ctrl, twin, y0=20e-6, adds_to="u")


def test_voltage_feedforward_learns_and_replays(pid_loop, tmp_path):
    twin, ctrl, Tu = pid_loop
    T = L.closed_loop_response(ctrl, twin, y0=20e-6)
    assert abs(Tu(20.0)) < abs(T(20.0)) * 1e-3   # m/V, and the integral action rejects a voltage at low frequency
    ref = ps.sine_reference(20.0)
    opts = L.ILCOptions(adds_to="u", gain=1.0, sensor_bandwidth=10e3)
    res = L.learn(L.TwinTrials(twin, ctrl, seed=4), ref, trials=4, response=Tu, options=opts)
    e = res.column("e_rms_permille")
    assert res.rho < 0.1
    assert np.all(np.diff(e[:3]) < 0) and e[-1] < e[0] / 50
    ff = L.load_feedforward(res.feedforward.save(tmp_path / "ff.npz"))
    assert ff.adds_to == "u" and np.ptp(ff.values) > 0.1   # volts
    sim = ps.simulate(twin, controller=ctrl, reference=ref, duration=0.15, fs=FS, seed=4 + 4, feedforward=ff)
    r0 = ref(sim.t)
    e_sim = np.sqrt(np.mean((sim.x[1000:, 0] - r0[1000:]) ** 2)) / np.ptp(r0) * 1e3
    assert e_sim == pytest.approx(e[-1], rel=1e-2)
    np.testing.assert_array_equal(sim.r[:, 0], r0)     # the reference is left alone
    with pytest.raises(ParameterError, match="no learned reference"):
        ff.applied(ref)


def test_voltage_feedforward_inputs_are_checked(pid_loop):
    twin, ctrl, Tu = pid_loop
    ref = ps.sine_reference(20.0)
    one = L.reference_period(ref, FS)
    with pytest.raises(ParameterError, match="voltage must hold one period"):
        L.TwinTrials(twin, ctrl).run_trial(one, cycles=1, voltage=np.zeros(10))
    with pytest.raises(ParameterError, match="adds_to"):
        L.ILCOptions(adds_to="force")

    class ReferenceOnly:
        fs = FS

        def run_trial(self, values, *, cycles, unit="m"):
            return SimpleNamespace(y=np.tile(values, cycles), fs=FS)
    with pytest.raises(ParameterError, match="voltage="):
        L.learn(ReferenceOnly(), ref, trials=1, response=Tu, options=L.ILCOptions(adds_to="u"))
    with pytest.raises(ParameterError, match="initial feedforward adds to"):
        L.learn(L.TwinTrials(twin, ctrl), ref, trials=1, response=Tu, options=L.ILCOptions(adds_to="u"),
                initial=L.Feedforward(values=np.zeros(one.size), fs=FS))
