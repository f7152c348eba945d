"""TwinInterface.lockstep (one compiled call) against the lockstep RealTimeLoop it replaces in
measure_loop: the same record bit for bit, and the loop itself where a limit would stop it."""

from __future__ import annotations

import numpy as np
import pytest

import piezostage as ps
from piezostage.analysis.measure import InjectedController, loop_experiment
from piezostage.deploy import RealTimeLoop, SafetyLimits, SafetyStopError, TwinInterface, measure_loop
from piezostage.deploy import measure as measure_mod
from piezostage.deploy.base import DeployError

FS = 10_000.0


@pytest.fixture(scope="module")
def controllers(twin, aismc_gains):
    """a built-in controller of each kind the study measures (the PID with its default supervisor on)"""
    return {"aismc": ps.AISMC(aismc_gains), "pid": ps.PID(ps.design_pid(twin, fs=FS))}


def _python_record(exp, iface, limits=None):
    loop = RealTimeLoop(exp.controller, iface, exp.reference, exp.fs, exp.n / exp.fs, limits=limits, realtime=False,
                        checkpoint_every=None, end_voltage="hold")
    res = loop.run()
    return res.y[:, 0], res.u[:, 0]


@pytest.mark.parametrize("kind", ["aismc", "pid"])
@pytest.mark.parametrize("injection", ["input", "reference"])
def test_lockstep_equals_the_python_loop(twin, controllers, kind, injection):
    ctrl = controllers[kind]
    exp = loop_experiment(ctrl, y0=20e-6, injection=injection, period=0.05, n_periods=3, settle=0.05, seed=4)
    y0, u0 = _python_record(exp, TwinInterface(twin, fs=FS, seed=4))
    state_python = ctrl.state
    iface = TwinInterface(twin, fs=FS, seed=4)
    iface.open()
    inner, added = (ctrl, None) if injection == "reference" else (exp.controller.inner, exp.d)
    y1, u1 = iface.lockstep(inner, exp.reference, added, bounds=SafetyLimits().bounds())
    assert np.array_equal(y0, y1) and np.array_equal(u0, u1)   # bit for bit
    assert np.array_equal(ctrl.state, state_python)            # the controller left in the same final state
    assert iface.k == exp.n
    assert not np.allclose(u1, u1[0])                          # a run that did something


def test_measure_loop_fast_path_equals_the_loop(twin, controllers, monkeypatch):
    ctrl = controllers["pid"]
    opts = dict(amplitude=5e-3, period=0.05, n_periods=3, settle=0.05, seed=2)
    fast = measure_loop(ctrl, twin, **opts)
    monkeypatch.setattr(measure_mod, "_lockstep", lambda *a: None)   # force the RealTimeLoop
    slow = measure_loop(ctrl, twin, **opts)
    for name in ("f", "L", "S", "T", "snr"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name), equal_nan=True), name
    assert fast.margins.as_dict() == slow.margins.as_dict()


def test_a_limit_falls_back_to_the_loop_and_stops_as_it_does(twin, controllers):
    ctrl = controllers["pid"]
    exp = loop_experiment(ctrl, y0=20e-6, period=0.05, n_periods=3, settle=0.05, seed=1)
    iface = TwinInterface(twin, fs=FS, seed=1)
    iface.open()
    lim = SafetyLimits(y_max=5e-6)   # crossed on the ramp to 20 um
    assert iface.lockstep(exp.controller.inner, exp.reference, exp.d, bounds=lim.bounds()) is None
    with pytest.raises(SafetyStopError) as err:
        measure_loop(ctrl, twin, limits=lim, period=0.05, n_periods=3, settle=0.05, seed=1)
    assert err.value.reason == "y_range"


def test_lockstep_refuses_what_it_cannot_run(twin, controllers):
    iface = TwinInterface(twin, fs=FS)
    iface.open()
    ref = np.zeros((10, 3))
    with pytest.raises(DeployError, match="built-in kernel"):
        iface.lockstep(InjectedController(controllers["pid"], np.zeros(10)), ref)
    with pytest.raises(DeployError, match="reference must be"):
        iface.lockstep(controllers["pid"], np.zeros((10, 2)))
    with pytest.raises(DeployError, match="added must be"):
        iface.lockstep(controllers["pid"], ref, np.zeros(9))
