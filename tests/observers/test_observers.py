"""Observers (METHOD §2): HGO poles and accuracy, noise gain, Levant's differentiator, and the dual
observer's Lyapunov function along simulated trajectories with exact velocity."""

import math

import numpy as np
import pytest

from piezostage import StageParams
from piezostage.errors import ParameterError
from piezostage.observers import HGO, DualObserver, LevantDifferentiator, hgo_noise_rms, lyapunov_derivative, lyapunov_function
from piezostage.observers._kernels import dual_observer_update
from piezostage.observers.hgo import hgo_matrices

DT = 5e-5
PO = 2 * math.pi * 2000


@pytest.mark.parametrize("method", ["euler", "alpha-beta"])
@pytest.mark.parametrize("po_ts", [0.3, 0.63, 1.0])
def test_hgo_double_pole(method, po_ts):
    F, _ = hgo_matrices(po_ts / DT, DT, method)
    ev = np.linalg.eigvals(F)
    assert ev == pytest.approx([1 - po_ts, 1 - po_ts], abs=2e-6)


@pytest.mark.parametrize("method", ["euler", "alpha-beta"])
def test_hgo_velocity_of_a_sine(method):
    f, A = 50.0, 10e-6
    w = 2 * math.pi * f
    t = np.arange(8000) * DT
    est = HGO(PO, DT, method=method).run(A * np.sin(w * t))
    v = A * w * np.cos(w * t)
    err = np.abs(est[4000:, 1] - v[4000:]).max() / (A * w)
    # the error is of the order (w/p_o) (phase) and (w/p_o)^2 (amplitude), far below 1
    assert err < 3 * w / PO
    assert err > 0.1 * (w / PO) ** 2  # it is a real estimate, not the exact derivative


def test_hgo_noise_gain_matches_monte_carlo():
    sigma = 2e-9
    pred = hgo_noise_rms(PO, DT, sigma)
    y = np.random.default_rng(1).standard_normal(400_000) * sigma
    est = HGO(PO, DT).run(y)[2000:, 1]
    assert est.std() == pytest.approx(pred, rel=0.03)
    assert 5e-6 < pred < 5e-5  # tens of um/s for 2 nm at p_o = 2 pi 2 kHz


def test_hgo_rejects_unstable_pole_and_bad_input():
    with pytest.raises(ParameterError, match="p_o"):
        HGO(2.0 / DT, DT)
    with pytest.raises(ParameterError):
        HGO(PO, DT).run([0.0, math.nan])


def test_hgo_update_equals_run_and_reset():
    y = np.random.default_rng(0).normal(size=50) * 1e-6
    h = HGO(PO, DT)
    step = np.array([h.update(v) for v in y])
    h.reset()
    assert np.array_equal(h.run(y), step)


def test_levant_differentiator_converges():
    f, A = 10.0, 10e-6
    w = 2 * math.pi * f
    t = np.arange(20000) * DT
    d = LevantDifferentiator(L=10 * A * w**2, dt=DT)
    est = d.run(A * np.sin(w * t))
    v = A * w * np.cos(w * t)
    # Euler chattering of zeta1 is about lam0 L T_s; the error stays within 10 % of the amplitude
    assert np.abs(est[10000:, 1] - v[10000:]).max() < 0.1 * A * w
    assert np.sqrt(np.mean((est[10000:, 1] - v[10000:]) ** 2)) < 0.05 * A * w
    assert est[0, 0] == 0.0


def _coupled_run(l0, l1, a=5000.0, dt=1e-6, T=0.1):
    """plant z (exact parameters, exact velocity), dual observer, and the sliding dynamics
    ds/dt = -(beta0/m) z0~ + (beta1 sigma1/m)|v| z1~ - a s (METHOD §2.2), explicit Euler for s"""
    p = StageParams()
    n = int(T / dt)
    t = np.arange(n) * dt
    w = 2 * math.pi * 20
    v = 15e-6 * w * np.sin(w * t)  # x = 15 um (1 - cos)
    obs = np.zeros(2)
    plant = np.array([8e-6, 8e-6])  # the true z sits in slot 0 (slot 1 is a dummy copy)
    s = 0.0
    V = np.empty(n)
    Vdot = np.empty(n)
    zt = np.empty((n, 2))
    zb = 1.5 * p.z_sat
    for k in range(n):
        e0, e1 = plant[0] - obs[0], plant[0] - obs[1]
        zt[k] = e0, e1
        V[k] = lyapunov_function(s, e0, e1, p, l0, l1)
        Vdot[k] = lyapunov_derivative(v[k], e0, e1, p, l0, l1) - a * s * s
        sdot = -(p.beta0 / p.m) * e0 + (p.beta1 * p.sigma1 / p.m) * abs(v[k]) * e1 - a * s
        dual_observer_update(obs, 0, v[k], s, p.sigma0, p.sigma1, l0, l1, zb, dt)
        dual_observer_update(plant, 0, v[k], 0.0, p.sigma0, p.sigma1, 0.0, 0.0, 1.0, dt)
        s += dt * sdot
    return t, V, Vdot, zt


@pytest.mark.parametrize("l0, l1", [(0.234, 2e3), (0.469, 2e3), (0.05, 200.0)])
def test_dual_observer_lyapunov_derivative_is_nonpositive(l0, l1):
    t, V, Vdot, zt = _coupled_run(l0, l1)
    assert np.all(Vdot <= 0.0)
    dV = np.diff(V)
    # V never increases beyond the O(dt^2) error of one explicit step (largest at the first step,
    # where s jumps by dt*ds/dt while z~ has not moved yet)
    assert dV.max() <= 1e-5 * V[0]
    # the numerical derivative follows the analytic one (the cross terms cancel exactly)
    num = dV / np.diff(t)
    big = (np.abs(Vdot[:-1]) > 0.05 * np.abs(Vdot).max()) & (t[:-1] > 1e-3)  # after the first-step jump of s
    assert num[big] == pytest.approx(Vdot[:-1][big], rel=0.05)
    assert np.median(np.abs(num[big] / Vdot[:-1][big] - 1)) < 0.005
    assert V[-1] < 0.2 * V[0]


def test_dual_observer_wrong_sign_breaks_the_cancellation():
    """with the sign of l0 flipped the cross term s*z0~ no longer cancels: V increases somewhere"""
    t, V, Vdot, zt = _coupled_run(-0.234, 2e3)
    assert np.diff(V).max() > 1e-3 * V[0]


def test_dual_observer_projection_and_class():
    p = StageParams()
    d = DualObserver(p, l0=0.2, l1=2e3, dt=DT)
    out = d.run(np.full(5000, 0.05), np.full(5000, -1.0))  # drive hard upwards
    assert np.all(np.abs(out) <= 1.5 * p.z_sat + 1e-18)
    assert out[-1, 0] == pytest.approx(1.5 * p.z_sat)
    assert d.force(0.05) == pytest.approx(p.beta0 * out[-1, 0] - p.beta1 * p.sigma1 * 0.05 * out[-1, 1])
    d.reset()
    assert np.array_equal(d.state, [0.0, 0.0])
