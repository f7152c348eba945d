"""One name, one unit in a SimulationResult: ``r`` is the reference [m] (NaN in open loop), ``excitation``
the open-loop voltage [V] (NaN in closed loop); the columns and the tracking error follow."""

import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import SimulationError

FS = 10e3


@pytest.fixture(scope="module")
def twin():
    return ps.digital_twin(ideal=True)


def test_open_loop_keeps_its_voltage_out_of_r(twin):
    res = ps.simulate(twin, excitation=ps.paper_sine(), duration=0.02, fs=FS, axis=("x", "y"))
    assert not res.closed_loop and res.excitation.shape == res.r.shape == (200, 2)
    np.testing.assert_allclose(res.excitation[:, 0], ps.paper_sine()(res.t), rtol=0, atol=1e-15)  # V
    assert np.all(np.isnan(res.r))
    assert set(res.columns()) == {"t_s", "u_V", "x_um", "y_um"}
    with pytest.raises(SimulationError, match="open-loop run has no reference.*excitation \\[V\\]"):
        res.error
    assert not res.excitation.flags.writeable


def test_closed_loop_r_is_the_reference_in_metres(twin):
    ctrl = ps.PID(ps.design_pid(twin, fs=FS))
    ref = ps.sine_reference(10.0)
    res = ps.simulate(twin, controller=ctrl, reference=ref, duration=0.02, fs=FS)
    assert res.closed_loop and np.all(np.isnan(res.excitation))
    np.testing.assert_allclose(res.r[:, 0], ref(res.t), rtol=0, atol=1e-18)  # m
    assert 0 < np.max(res.r) < 1e-4
    np.testing.assert_array_equal(res.error, res.x - res.r)
    np.testing.assert_allclose(res.columns()["r_um"], res.r[:, 0] * 1e6)
