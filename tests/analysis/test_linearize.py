"""Linearisation of the stage models: poles against the hand-derived model, the exact sampled form
against the simulator and a fine discretisation, the hysteresis branches, python-control interop."""

import dataclasses
import math

import control as ct
import numpy as np
import pytest

import piezostage as ps
from piezostage.analysis import linearize, zoh_discretize
from piezostage.errors import ParameterError


def _hand_poles(p: ps.StageParams, r: ps.Realism) -> np.ndarray:
    """the poles of the twin's linear model derived by hand: mechanics m s^2 + c s + (k + beta0 sigma0),
    amplifier and sensor first-order lags, second mode s^2 + 2 zeta w s + w^2 (a cascade)"""
    k_ss = p.k + p.beta0 * p.sigma0
    disc = math.sqrt(4 * p.m * k_ss - p.c ** 2)
    mech = [(-p.c + 1j * disc) / (2 * p.m), (-p.c - 1j * disc) / (2 * p.m)]
    w2 = 2 * math.pi * r.mode2_freq
    z2 = r.mode2_zeta
    mode2 = [w2 * (-z2 + 1j * math.sqrt(1 - z2 ** 2)), w2 * (-z2 - 1j * math.sqrt(1 - z2 ** 2))]
    return np.array(mech + [-2 * math.pi * r.amp_bandwidth, -2 * math.pi * r.sensor_bandwidth] + mode2)


def _match(a, b):
    a = np.sort_complex(np.asarray(a))
    b = np.sort_complex(np.asarray(b))
    return np.max(np.abs(a - b) / np.abs(b))


def test_twin_nominal_poles_equal_the_hand_derived_model(twin):
    lp = linearize(twin)
    assert lp.state_names == ("x_m", "v_m_per_s", "ua_V", "q_m", "qd_m_per_s", "ys_m")
    assert _match(lp.poles(), _hand_poles(twin.x, twin.realism)) < 1e-9
    assert lp.delay == pytest.approx(1 / 20e3)          # realism.delay_samples at the default 20 kHz
    # the static gain: g_u / (k + beta0 sigma0) (the second mode adds kappa2 g_u / k)
    p = twin.x
    assert lp.dc_gain == pytest.approx(p.g_u / (p.k + p.beta0 * p.sigma0) + 0.01 * p.g_u / p.k, rel=1e-12)
    m1 = lp.modes()[0]
    assert m1["f_hz"] == pytest.approx(p.resonances_hz()["small_signal"], rel=1e-3)


def test_true_plant_has_the_mismatch_and_the_operating_point_stiffness(twin):
    t = twin.true_params("x")
    lp = linearize(twin, true=True, x0=20e-6)
    k_ss = t.k + 3 * t.psi[1] * (20e-6) ** 2 + t.beta0 * t.sigma0
    assert lp.stiffness == pytest.approx(k_ss)
    assert lp.modes()[0]["f_hz"] == pytest.approx(math.sqrt(k_ss / t.m) / (2 * math.pi), rel=1e-3)
    assert lp.operating_point["u0_V"] == pytest.approx((t.k * 20e-6 + t.psi[1] * (20e-6) ** 3) / t.g_u)


def test_hysteresis_branches():
    p = ps.StageParams()
    zs = p.z_sat
    assert linearize(p, direction=1, z0=zs).stiffness == pytest.approx(p.k)                      # saturated
    assert linearize(p, direction=-1, z0=zs).stiffness == pytest.approx(p.k + 2 * p.beta0 * p.sigma0)  # after a reversal
    assert linearize(p, direction=0, z0=0.7 * zs).stiffness == pytest.approx(p.k + p.beta0 * p.sigma0)
    # on a moving branch the |x'| z term changes the damping
    assert linearize(p, direction=1, z0=zs).damping == pytest.approx(p.c - p.beta1 * p.sigma1 * zs)
    with pytest.raises(ParameterError, match="z0 must lie within"):
        linearize(p, z0=2 * zs)
    with pytest.raises(ParameterError, match="direction"):
        linearize(p, direction=2)


def test_sampled_plant_equals_the_simulator_on_a_linear_stage():
    # a stage without hysteresis (beta0 = beta1 = 0, no Psi) is linear: the exact ZOH model must
    # reproduce the simulator's RK4 integration to its truncation error
    lin = ps.StageParams(beta0=0.0, beta1=0.0, b=45.0, psi=(0.0, 0.0, 0.0))
    st = ps.Stage(x=lin, realism=ps.Realism.ideal().replace(delay_samples=2, amp_bandwidth=3e3, sensor_bandwidth=10e3,
                                                             mode2_kappa=0.01, creep_amplitude=0.02))
    fs = 20e3
    u = 3.0 + 0.2 * np.random.default_rng(1).standard_normal(2000)
    res = ps.simulate(st, excitation=u, duration=u.size / fs, fs=fs, substeps=40)
    Gd = linearize(st, fs=fs).to_discrete(fs)
    y = ct.forced_response(Gd, T=np.arange(u.size) / fs, U=u).outputs
    assert np.max(np.abs(y - res.y[:, 0])) < 1e-8 * np.max(np.abs(res.y[:, 0]))


@pytest.mark.parametrize("delay_samples", [0.0, 1.0, 1.37, 2.5, 0.99])
def test_fractional_dead_time_equals_a_fine_discretisation(delay_samples):
    # x' = A x + B u(t - tau) under ZOH at Ts, against the same system sampled 100x finer, where the
    # delay is a whole number of fine samples
    A = np.array([[0.0, 1.0], [-4e6, -200.0]])
    B = np.array([[0.0], [4e6]])
    C = np.array([[1.0, 0.0]])
    Ts = 1e-4
    up = 100
    tau = delay_samples * Ts
    Ad, Bd, Cd, Dd = zoh_discretize(A, B, C, np.zeros((1, 1)), Ts, tau)
    u = np.random.default_rng(2).standard_normal(60)
    x = np.zeros(Ad.shape[0])
    y = []
    for uk in u:
        y.append(float(Cd[0] @ x + Dd[0, 0] * uk))
        x = Ad @ x + Bd[:, 0] * uk
    fine = ct.c2d(ct.ss(A, B, C, 0), Ts / up, "zoh")
    n_d = int(round(tau / (Ts / up)))
    uf = np.concatenate([np.zeros(n_d), np.repeat(u, up)])[: u.size * up]
    yf = ct.forced_response(fine, T=np.arange(uf.size) * Ts / up, U=uf).outputs[::up]
    np.testing.assert_allclose(y, yf, atol=1e-9 * np.max(np.abs(yf)))


def test_python_control_interop(twin):
    lp = linearize(twin)
    G = lp.statespace(pade_order=4)
    assert isinstance(G, ct.StateSpace) and G.input_labels == ["u_V"] and G.output_labels == ["y_m"]
    assert G.nstates == lp.A.shape[0] + 4
    f = np.array([10.0, 300.0, 1000.0])
    Gf = ct.frequency_response(G, 2 * np.pi * f).complex.ravel()
    np.testing.assert_allclose(Gf, lp.frequency_response(f), rtol=1e-6)   # Pade(4) of 50 us at <= 1 kHz
    Gd = lp.to_discrete(20e3)
    assert Gd.dt == pytest.approx(5e-5) and Gd.nstates == lp.A.shape[0] + 1
    # the sampled plant equals python-control's ZOH of the delay-free model times z^-1
    ref = ct.c2d(ct.ss(lp.A, lp.B, lp.C, lp.D), 5e-5, "zoh") * ct.tf([1], [1, 0], 5e-5)
    z = np.exp(2j * np.pi * f / 20e3)
    np.testing.assert_allclose(lp.discrete_response(f, 20e3), np.asarray(ref(z)).ravel(), rtol=1e-9)


def test_identified_models():
    from piezostage.identification import IdentifiedModel
    from piezostage.models.hysteresis import BoucWenOscillatorParams

    hfm = IdentifiedModel(family="hfm", params=ps.StageParams(), dynamics="full", dt=1e-4, dead_time=1.3e-4)
    lp = linearize(hfm)
    assert lp.delay == pytest.approx(1.3e-4) and lp.state_names == ("x_m", "v_m_per_s")
    assert linearize(hfm, delay_samples=1).delay == pytest.approx(2.3e-4)
    bw = BoucWenOscillatorParams()
    bwm = IdentifiedModel(family="bouc-wen", params=bw, dynamics="full", dt=1 / 750, input_gain=1.0)
    poles = linearize(bwm).poles()
    assert _match(poles, np.roots([bw.m_L, bw.c_L, bw.k_L + bw.alpha])) < 1e-12
    qs = dataclasses.replace(hfm, dynamics="quasi-static")
    with pytest.raises(ParameterError, match="quasi-static"):
        linearize(qs)
    with pytest.raises(ParameterError, match="true=True needs a Stage"):
        linearize(ps.StageParams(), true=True)


def test_one_home_for_linearisation(twin):
    # linearisation lives in piezostage.analysis only (the layers: models, identification and controllers
    # sit below it and import nothing from it); the model classes carry no linearize() method
    from piezostage.identification import IdentifiedModel

    for cls in (ps.StageParams, ps.Stage, IdentifiedModel, ps.KernelController):
        assert not hasattr(cls, "linearize"), cls
    m = IdentifiedModel(family="hfm", params=twin.x, dynamics="full", dt=5e-5, dead_time=2e-5)
    assert linearize(m).delay == pytest.approx(2e-5)
    from piezostage.analysis import linearize_controller

    lc = linearize_controller(ps.PID(ps.design_pid(twin)), linearize(twin, x0=20e-6))
    assert lc.kind == "pid" and lc.exact
