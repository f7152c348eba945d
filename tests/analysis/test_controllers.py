"""Controllers as discrete linear systems: against the hand-derived PID and against the kernels'
own small-signal response about the loop equilibrium."""

import numpy as np
import pytest

import piezostage as ps
from piezostage.analysis import linearize, linearize_controller
from piezostage.analysis.linearize import ss_frequency_response
from piezostage.controllers.baselines import pid_discrete
from piezostage.errors import ParameterError


@pytest.fixture(scope="module")
def plant(twin):
    return linearize(twin, true=True, x0=20e-6)


def test_pid_equals_the_hand_derived_transfer_function(twin, plant):
    g = ps.PIDGains(fs=20e3, kp=5e3, ki=1.5e7, kd=0.5, derivative_cutoff=3000.0, feedforward=twin.x)
    lc = linearize_controller(ps.PID(g), plant)
    assert lc.exact
    f = np.geomspace(1.0, 9000.0, 60)
    ref = np.asarray(pid_discrete(g)(np.exp(2j * np.pi * f / g.fs))).ravel()
    np.testing.assert_allclose(lc.frequency_response(f), ref, rtol=1e-7)
    # the operating point holds the plant's equilibrium voltage
    assert lc.operating_point["u0_V"] == pytest.approx(plant.operating_point["u0_V"], rel=1e-6)
    assert lc.operating_point["reached"].startswith("closed loop")


def _small_signal(ctrl, lc, plant, n=400, amp=1e-10, seed=0):
    """u deviation of the kernel under a small random y about the operating state, and the linear model's"""
    # the operating state: rerun the settling exactly as linearize_controller did
    from piezostage.analysis.controllers import _settle

    b = ctrl.kernel
    p = np.array(b.params)
    s = np.array(b.state0)
    _settle(b.step, p, s, lc.operating_point["y0_m"], plant, 1 / ctrl.dt, 4000)
    y0 = lc.operating_point["y0_m"]
    dy = amp * np.random.default_rng(seed).standard_normal(n)
    s_ref = s.copy()
    u_nom = np.array([b.step(p, s_ref, y0, y0, np.nan, np.nan) for _ in range(n)])
    u_pert = np.array([b.step(p, s, y0 + dy[k], y0, np.nan, np.nan) for k in range(n)])
    x = np.zeros(lc.n_states)
    u_lin = np.empty(n)
    for k in range(n):
        u_lin[k] = lc.C[0] @ x + lc.D[0, 1] * dy[k]
        x = lc.A @ x + lc.B[:, 1] * dy[k]
    return u_pert - u_nom, u_lin


@pytest.mark.parametrize("kind", ["smc", "smc-pi", "pid-feedforward"])
def test_linear_model_reproduces_a_differentiable_kernel(kind, twin, plant):
    if kind == "smc":
        ctrl = ps.SMC(ps.design_smc(twin))
    elif kind == "smc-pi":
        ctrl = ps.SMCPI(ps.design_smc_pi(twin))
    else:
        ctrl = ps.PID(ps.PIDGains(fs=20e3, kp=5e3, ki=1.5e7, kd=0.5, feedforward=twin.x))
    lc = linearize_controller(ctrl, plant)
    assert lc.exact, lc.note
    du, du_lin = _small_signal(ctrl, lc, plant)
    # 0.1 nm keeps the second-order terms of the kernel (Psi'' dy^2) below 1e-6 of the response
    assert np.max(np.abs(du - du_lin)) < 1e-5 * np.max(np.abs(du))


@pytest.mark.parametrize("variant", ["plain", "notch-lagcomp"])
def test_aismc_linear_model_is_the_describing_function_of_its_kernel(variant, twin, plant):
    g = ps.design_aismc(twin)
    if variant != "plain":
        g = g.replace(notch_freq=4200.0, notch_q=3.0, lag_compensation=5e-5)
    ctrl = ps.AISMC(g)
    lc = linearize_controller(ctrl, plant)
    # at the loop equilibrium on the true plant the hysteresis estimates are not zero (they absorbed
    # the model mismatch): |v| z terms make a kink, the model is the mean slope
    assert not lc.exact and "kink" in lc.note
    b = ctrl.kernel
    p = np.array(b.params)
    y0 = lc.operating_point["y0_m"]
    fs = 1 / ctrl.dt
    from piezostage.analysis.controllers import _settle

    for f in (50.0, 400.0, 1500.0):
        s = np.array(b.state0)
        _settle(b.step, p, s, y0, plant, fs, 4000)
        n_per = int(round(fs / f * 8))           # 8 periods, whole samples: f on the FFT grid of the last 4
        k = np.arange(2 * n_per)
        a = 1e-9
        s_ref = s.copy()
        u = np.array([b.step(p, s, y0 + a * np.sin(2 * np.pi * f * kk / fs), y0, np.nan, np.nan) for kk in k])
        u0 = np.array([b.step(p, s_ref, y0, y0, np.nan, np.nan) for _ in k])
        du = (u - u0)[n_per:]
        # first harmonic by least squares (absolute time), with a linear drift: the DC of |v| recentres
        # z0_hat slowly. For y = a sin(w t) a linear u/y = G gives a (Re G sin(w t) + Im G cos(w t)).
        t = k[n_per:] / fs
        M = np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t), t], axis=1)
        c = np.linalg.lstsq(M, du, rcond=None)[0]
        G = -lc.frequency_response(np.array([f]))[0]
        np.testing.assert_allclose(c[:2], [a * G.real, a * G.imag], rtol=0, atol=2e-3 * a * abs(G))


def test_notch_states_are_part_of_the_aismc_model(twin, plant):
    g = ps.design_aismc(twin)
    plain = linearize_controller(ps.AISMC(g), plant)
    notched = linearize_controller(ps.AISMC(g.replace(notch_freq=4200.0, notch_q=2.0)), plant)
    assert notched.n_states == plain.n_states + 2
    # the notch removes the controller's response at its frequency
    K = notched.frequency_response(np.array([4200.0, 100.0]))
    K0 = plain.frequency_response(np.array([4200.0, 100.0]))
    assert abs(K[0]) < 1e-6 * abs(K0[0]) and abs(K[1] / K0[1]) == pytest.approx(1.0, rel=0.02)


def test_levant_differentiator_is_not_differentiable(twin, plant):
    g = ps.design_aismc(twin).replace(velocity_observer="levant", levant_L=50.0)
    lc = linearize_controller(ps.AISMC(g), plant)
    assert not lc.exact and lc.disagreement > 1e-3 and "approximate" in lc.note


def test_statespace_forms(twin, plant):
    lc = linearize_controller(ps.PID(ps.design_pid(twin)), plant)
    G = lc.statespace()
    assert G.input_labels == ["r_m", "y_m"] and G.output_labels == ["u_V"] and G.dt == pytest.approx(5e-5)
    K = lc.feedback()
    f = np.array([10.0, 500.0])
    z = np.exp(2j * np.pi * f * 5e-5)
    np.testing.assert_allclose(np.asarray(K(z)).ravel(), lc.frequency_response(f), rtol=1e-12)
    # u / r with y held: the PID's integral plus the model feedforward
    assert np.all(np.isfinite(lc.reference_response(f)))
    assert ss_frequency_response(lc.A, lc.B[:, :1], lc.C, lc.D[:, :1], z).shape == (2,)


def test_a_saturated_controller_is_refused(twin):
    g = ps.PIDGains(fs=20e3, ki=1e7, u_max=0.5)      # cannot reach the 1.6 V the operating point needs
    with pytest.raises(ParameterError, match="saturates"):
        linearize_controller(ps.PID(g), linearize(twin, x0=20e-6))
    # without a plant the operating point is the controller's own at y = r: here u = 0 = u_min, a kink
    lc = linearize_controller(ps.PID(g), y0=20e-6)
    assert not lc.exact
