"""METHOD §6.2 metrics and the transient figures against hand-computed values."""

import math

import numpy as np
import pytest

from piezostage.errors import ParameterError
from piezostage.simulation.metrics import tracking_metrics, transient_metrics

DT = 1e-3


def _run():
    """6 samples; the window t >= 2 ms holds samples 2..5"""
    t = np.arange(6) * DT
    r = np.array([9.0, 9.0, 10.0, 12.0, 14.0, 12.0]) * 1e-6          # window range 14 - 10 = 4 um
    e = np.array([500.0, 300.0, 1.0, -1.0, 1.0, -1.0]) * 1e-9          # rms = max = 1 nm in the window
    x = r + e
    y = x + np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0]) * 1e-9            # measured: +3 nm on sample 2
    u = np.array([0.0, 7.5, 1.0, 1.5, 2.5, 2.0])                        # increments in W: 0.5, 1.0, -0.5
    k = np.array([50.0, 40.0, 30.0, 20.0, 10.0, 20.0])
    return t, r, x, y, u, k


def test_tracking_metrics_hand_computed():
    t, r, x, y, u, k = _run()
    m = tracking_metrics(t, r, x, y, u, t_start=2 * DT, k_hat=k)
    assert m["range_um"] == pytest.approx(4.0)
    assert m["e_rms_nm"] == pytest.approx(1.0)
    assert m["e_max_nm"] == pytest.approx(1.0)
    assert m["e_rms_permille"] == pytest.approx(1e-9 / 4e-6 * 1e3)      # 0.25 per mille
    assert m["e_max_permille"] == pytest.approx(0.25)
    # measured: errors (4, -1, 1, -1) nm -> rms sqrt(19/4), max 4
    assert m["e_rms_nm_measured"] == pytest.approx(math.sqrt(19 / 4))
    assert m["e_max_nm_measured"] == pytest.approx(4.0)
    assert m["e_max_permille_measured"] == pytest.approx(1.0)
    du = np.array([0.5, 1.0, -0.5])
    assert m["du_std_mV"] == pytest.approx(np.std(du) * 1e3)            # population std: sqrt(7/18) V
    assert m["du_std_mV"] == pytest.approx(math.sqrt(7 / 18) * 1e3)
    assert m["u_tv_V"] == pytest.approx(2.0)
    assert m["u_mean_V"] == pytest.approx(7.0 / 4)
    assert m["k_hat_mean"] == pytest.approx(20.0)
    assert m["k_hat_final"] == pytest.approx(20.0)
    # u = 0 and u = 7.5 saturate, both before the window
    assert m["saturation_s"] == pytest.approx(2 * DT)
    assert m["saturation_window_s"] == 0.0
    assert m["window_s"] == pytest.approx(4 * DT)


def test_tracking_metrics_without_gain_and_limits():
    t, r, x, y, u, _ = _run()
    m = tracking_metrics(t, r, x, y, u, t_start=0.0, u_min=1.0, u_max=2.0)
    assert m["k_hat_mean"] is None and m["k_hat_final"] is None
    # with limits [1, 2]: samples 0 (0 V), 1 (7.5 V), 2 (1 V), 4 (2.5 V), 5 (2 V) are at a limit
    assert m["saturation_s"] == pytest.approx(5 * DT)
    # before t_control the input chain holds its initial voltage: not counted
    m2 = tracking_metrics(t, r, x, y, u, t_start=0.0, u_min=1.0, u_max=2.0, t_control=2 * DT)
    assert m2["saturation_s"] == pytest.approx(3 * DT)
    assert m["e_max_nm"] == pytest.approx(500.0)
    assert m["range_um"] == pytest.approx(5.0)


def test_tracking_metrics_rejects_bad_input():
    t, r, x, y, u, _ = _run()
    with pytest.raises(ParameterError, match="range is 0"):
        tracking_metrics(t, np.full(6, 1e-5), x, y, u, t_start=0.0)
    with pytest.raises(ParameterError, match="holds 1 sample"):
        tracking_metrics(t, r, x, y, u, t_start=5 * DT)
    with pytest.raises(ParameterError, match="x must have 6 samples"):
        tracking_metrics(t, r, x[:5], y, u, t_start=0.0)
    with pytest.raises(ParameterError, match="finite"):
        tracking_metrics(t, r, np.where(t > 0.002, np.nan, x), y, u, t_start=0.0)


def test_transient_metrics_hand_computed():
    t = np.arange(12) * DT                                               # 0 .. 11 ms
    r = np.full(12, 20e-6)
    e = np.array([20000, 5000, 1000, 300, 90, 150, 80, 50, 20, 10, 5, 1]) * 1e-9
    u = np.array([0.0, 7.5, 3.0, 2.0, 2.5, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0])
    m = transient_metrics(t, r, r + e, u)
    assert m["e_1ms_nm"] == pytest.approx(5000)
    assert m["e_2ms_nm"] == pytest.approx(1000)
    assert m["e_3ms_nm"] == pytest.approx(300)
    assert m["e_5ms_nm"] == pytest.approx(150)
    # |e| >= 100 nm last at 5 ms -> settled for good from 6 ms (the dip to 90 nm at 4 ms does not count)
    assert m["settling_ms"] == pytest.approx(6.0)
    assert m["u_peak_V"] == 7.5
    # over t <= 10 ms: 7.5 + 4.5 + 1 + 0.5 + 0.5 = 14
    assert m["effort_tv_V"] == pytest.approx(14.0)


def test_transient_never_settles():
    t = np.arange(5) * DT
    r = np.zeros(5)
    m = transient_metrics(t, r, r + 1e-6, np.ones(5), times=(1e-3, 9e-3))
    assert m["settling_ms"] is None
    assert m["e_1ms_nm"] == pytest.approx(1000)
    assert m["e_9ms_nm"] is None                                         # beyond the run
