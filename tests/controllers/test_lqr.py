"""Nominal optimal control (METHOD §3.3): closed-form LQR gains, fixed-time gains, gain table."""

import math

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezostage.controllers.lqr import (A_ERR, B_ERR, fixed_time_gain_table, fixed_time_gains, lqr_gains,
                                        lqr_gains_from_weights, lqr_weights)
from piezostage.errors import ParameterError


@pytest.mark.parametrize("q1, q2, r", [(1.0, 0.0, 1.0), (3.0, 5.0, 2.0), (1.6e13, 2e6, 1.0), (2.5e9, 0.0, 0.01),
                                       (7.0, 1e4, 3e-3)])
def test_closed_form_lqr_gains(q1, q2, r):
    k = lqr_gains_from_weights(np.diag([q1, q2]), r)
    k1 = math.sqrt(q1 / r)
    k2 = math.sqrt(q2 / r + 2 * k1)
    assert k == pytest.approx([k1, k2], rel=1e-8)
    # an independent implementation agrees
    K, _, _ = control.lqr(A_ERR, B_ERR, np.diag([q1, q2]), [[r]])
    assert np.asarray(K).ravel() == pytest.approx([k1, k2], rel=1e-6)


@pytest.mark.parametrize("f_n, zeta", [(400.0, 1 / math.sqrt(2)), (150.0, 0.9), (1000.0, 1.5)])
def test_lqr_parametrisation_by_bandwidth(f_n, zeta):
    wn = 2 * math.pi * f_n
    k1, k2 = lqr_gains(f_n, zeta)
    assert k1 == pytest.approx(wn**2, rel=1e-8)
    assert k2 == pytest.approx(2 * zeta * wn, rel=1e-8)
    Q, r = lqr_weights(f_n, zeta, r=2.0)
    assert Q[0, 0] == pytest.approx(wn**4 * 2.0) and Q[1, 1] == pytest.approx((4 * zeta**2 - 2) * wn**2 * 2.0, abs=1e-6)


def test_lqr_default_values_of_method():
    k1, k2 = lqr_gains(400.0)
    assert k1 == pytest.approx(6.32e6, rel=2e-3) and k2 == pytest.approx(3.55e3, rel=2e-3)


def test_lqr_rejects_low_damping_and_bad_weights():
    with pytest.raises(ParameterError, match="zeta"):
        lqr_gains(400.0, 0.5)
    with pytest.raises(ParameterError, match="Q"):
        lqr_gains_from_weights(np.diag([1.0, -1.0]))
    with pytest.raises(ParameterError, match="q1"):
        lqr_gains_from_weights(np.diag([0.0, 1.0]))


@pytest.mark.parametrize("tau", [1e-4, 5e-4, 2e-3, 1e-2])
@pytest.mark.parametrize("r", [1.0, 1e-3])
def test_fixed_time_gains_for_zero_Q(tau, r):
    k = fixed_time_gains(tau, None, r)
    assert k == pytest.approx([6 / tau**2, 4 / tau], rel=1e-9)


def test_fixed_time_gains_tend_to_lqr_for_long_horizons():
    Q, r = lqr_weights(400.0)
    assert fixed_time_gains(0.05, Q, r) == pytest.approx(lqr_gains(400.0), rel=1e-6)


def test_gain_table_rows_and_switch():
    Q, r = lqr_weights(150.0)
    tab = fixed_time_gain_table(fs=20000.0, T_f=2e-3, tau_min=5e-4, Q=Q, r=r)
    assert tab.shape == (31, 2)  # t_k = 0 .. 1.5 ms
    for k in (0, 7, 30):
        assert tab[k] == pytest.approx(fixed_time_gains(2e-3 - k / 20000.0, Q, r), rel=1e-12)
    # k2(tau_min) T_s <= 0.4 (METHOD §3.8; 4/tau_min T_s = 0.4 exactly for Q = 0, a hair above with Q)
    assert tab[-1, 1] / 20000.0 == pytest.approx(0.4, rel=1e-3)
    with pytest.raises(ParameterError, match="tau_min"):
        fixed_time_gain_table(fs=20000.0, T_f=1e-3, tau_min=2e-3)


@pytest.mark.parametrize("Q", [None, "150"])
def test_fixed_time_law_reaches_zero_at_T_f(Q):
    """the terminal-constrained feedback drives any state to zero at T_f (continuous time)"""
    Qm = None if Q is None else lqr_weights(150.0)[0]
    T_f = 2e-3

    def rhs(t, x):
        k = fixed_time_gains(T_f - t, Qm)
        return [x[1], -(k[0] * x[0] + k[1] * x[1])]

    x0 = np.array([-20e-6, 6e-4])
    sol = solve_ivp(rhs, (0.0, T_f * (1 - 1e-3)), x0, rtol=1e-10, atol=1e-16, method="LSODA")
    e_end = abs(sol.y[0, -1])
    assert e_end < 1e-5 * abs(x0[0])
    # the LQR of the same Q has not converged by then
    k1, k2 = lqr_gains(150.0)
    sl = solve_ivp(lambda t, x: [x[1], -(k1 * x[0] + k2 * x[1])], (0.0, T_f), x0, rtol=1e-10, atol=1e-16)
    assert abs(sl.y[0, -1]) > 100 * e_end


def test_memoised_riccati_solve_is_the_solve_bit_for_bit():
    """the gains of the same weights are solved once per process: the same numbers as scipy's solve each time,
    and a caller that changes its array does not change what the next caller gets"""
    import scipy.linalg

    for f_n, zeta in ((310.0, 0.7071067811865476), (310.0, 0.9), (123.4, 1.0)):
        Q, r = lqr_weights(f_n, zeta)
        P = scipy.linalg.solve_continuous_are(A_ERR, B_ERR, Q, np.array([[r]]))
        expected = (B_ERR.T @ P / r).ravel()
        first = lqr_gains_from_weights(Q, r)
        assert first.tobytes() == expected.tobytes()
        first[:] = -1.0
        again = lqr_gains_from_weights(Q.copy(), r)
        assert again.tobytes() == expected.tobytes() and again.flags.writeable
    # a different weight is a different solve
    assert lqr_gains_from_weights(np.diag([4.0, 1.0]))[0] != lqr_gains_from_weights(np.diag([9.0, 1.0]))[0]
