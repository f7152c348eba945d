"""settling_periods: the periods a trial lets the loop settle before it learns, by its stated criterion."""

from types import SimpleNamespace

import numpy as np
import pytest

import piezostage as ps
from piezostage import learning as L
from piezostage.errors import ParameterError

FS = 20e3


class Decaying:
    """the reference plus a decaying transient A exp(-t / tau) and white noise sigma on the reading"""

    def __init__(self, A, tau, sigma, seed=0):
        self.A, self.tau, self.sigma, self.fs = A, tau, sigma, FS
        self.rng = np.random.default_rng(seed)

    def run_trial(self, values, *, cycles, unit="m"):
        t = np.arange(values.size * cycles) / FS
        y = np.tile(values, cycles) + self.A * np.exp(-t / self.tau) + self.sigma * self.rng.standard_normal(t.size)
        return SimpleNamespace(y=y, fs=FS)


def test_settles_where_the_transient_falls_below_half_the_noise():
    ref = ps.sine_reference(50.0)        # 20 ms periods
    A, tau, sigma = 1e-6, 0.05, 2e-9
    got = L.settling_periods(Decaying(A, tau, sigma), ref)
    # the transient's RMS over period p, against the bound sqrt(tolerance^2 + 1/q) sigma with q = 10
    p = np.arange(40)
    rms = A * np.sqrt(tau / (2 * 0.02) * (np.exp(-2 * p * 0.02 / tau) - np.exp(-2 * (p + 1) * 0.02 / tau)))
    expected = int(np.argmax(rms < np.sqrt(0.5 ** 2 + 0.1) * sigma))
    assert abs(got - expected) <= 1
    assert L.settling_periods(Decaying(0.0, tau, sigma), ref) == 0
    with pytest.raises(ParameterError, match="not settled"):
        L.settling_periods(Decaying(A, 1.0, sigma), ref)
    with pytest.raises(ParameterError, match="max_periods"):
        L.settling_periods(Decaying(A, tau, sigma), ref, max_periods=2)


def test_the_slow_aismc_loop_settles_later_than_the_pid():
    twin = ps.digital_twin()
    multi = ps.multi_reference()
    aismc = ps.AISMC(ps.design_aismc(twin, fs=FS))
    pid = ps.PID(ps.design_pid(twin, fs=FS, kd=0.0, notch=False))
    n_a = L.settling_periods(L.TwinTrials(twin, aismc), multi)
    n_p = L.settling_periods(L.TwinTrials(twin, pid), multi)
    assert n_a >= 3 > n_p
