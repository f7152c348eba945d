"""The repetitive stage's convergence figure on the linearised loop predicts what the twin does: a lead
with rho < 1 learns the periodic error away, one with rho > 1 makes it grow period after period."""

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.repetitive import RepetitiveParams
from piezostage.errors import ParameterError
from piezostage.learning import design_repetitive, repetitive_response, repetitive_rho

FS = 20_000.0
PERIOD = 0.05  # the 20 Hz sine: 1000 samples


def test_rho_predicts_convergence_and_divergence_on_the_twin(twin):
    gains = ps.design_pid(twin, fs=FS, kd=0.0, notch=False)
    ctrl = ps.PID(gains)
    T = repetitive_response(ctrl, twin)
    rho = {lead: repetitive_rho(RepetitiveParams(period=PERIOD, lead=lead), T, FS) for lead in (5, 30)}
    assert rho[5] < 0.8 and rho[30] > 1.05, rho
    best, rho_best = design_repetitive(ctrl, twin, PERIOD, leads=range(0, 31, 5))
    assert rho_best == min(repetitive_rho(RepetitiveParams(period=PERIOD, lead=k), T, FS) for k in range(0, 31, 5))
    assert rho_best <= rho[5] and best.period == PERIOD
    n = int(PERIOD * FS)
    for lead in (5, 30):
        res = ps.simulate(twin, controller=ps.with_repetitive(gains, PERIOD, lead=lead, sensor_bandwidth=10e3),
                          reference=ps.sine_reference(20.0), duration=24 * PERIOD, fs=FS)
        e = np.sqrt(np.mean((res.x[:, 0] - res.r[:, 0]).reshape(24, n) ** 2, axis=1))
        if rho[lead] < 1:
            assert e[-1] < 0.01 * e[0] and e[-1] <= 1.2 * e[12:].min() + twin.realism.noise_rms
        else:
            assert e[-1] > 5 * e.min(), e  # grows again after its best


def test_bad_input():
    with pytest.raises(ParameterError, match="params must be RepetitiveParams"):
        repetitive_rho({"period": 0.05}, lambda f: np.ones_like(f), FS)
    with pytest.raises(ParameterError, match="whole number of samples"):
        repetitive_rho(RepetitiveParams(period=0.0500123), lambda f: np.ones_like(f), FS)
    # an ideal loop (T = 1) with no lead: rho = max |Q| |1 - k_r| = 1 - k_r
    assert repetitive_rho(RepetitiveParams(period=PERIOD, lead=0, gain=0.4), lambda f: np.ones_like(f), FS) == \
        pytest.approx(0.6, abs=1e-3)
    with pytest.raises(ParameterError, match="chooses the lead"):
        design_repetitive(ps.PID(ps.PIDGains(fs=FS, kp=0.0, ki=1.0, kd=0.0)), None, PERIOD, lead=3)
