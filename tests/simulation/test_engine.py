"""The fused sampled-data simulator against independent references and its boundary checks."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import piezostage as ps
from piezostage.errors import ParameterError, SimulationError
from piezostage.models import Realism, Stage, StageParams


def reference_rhs(p: StageParams, r: Realism, kappa_other=0.0):
    """an independent (pure Python) right-hand side of Eq. (6) plus the realism items"""
    w_a = 2 * np.pi * r.amp_bandwidth
    w_s = 2 * np.pi * r.sensor_bandwidth
    w2 = 2 * np.pi * r.mode2_freq

    def f(t, s, u):
        x, v, z, q, qd, ua, ys, c1, c2 = s
        ueff = ua if w_a > 0 else u
        F = p.T * p.k_am * ueff
        c = p.b + p.beta1 * p.sigma0 + p.beta2
        psi = p.psi[0] * x + p.psi[1] * x**3 + p.psi[2] * x**5
        acc = (F - c * v - p.k * x - psi - p.beta0 * z + p.beta1 * p.sigma1 * abs(v) * z) / p.m
        dz = p.sigma0 * v - p.sigma1 * abs(v) * z
        if r.mode2_kappa > 0:
            dq, dqd = qd, r.mode2_kappa * w2**2 * F / p.k - 2 * r.mode2_zeta * w2 * qd - w2**2 * q
        else:
            dq = dqd = 0.0
        dua = w_a * (u - ua) if w_a > 0 else 0.0
        if r.creep_amplitude > 0:  # two Kelvin-Voigt elements sharing the amplitude
            dc1 = (0.5 * r.creep_amplitude * F / p.k - c1) / r.creep_tau[0]
            dc2 = (0.5 * r.creep_amplitude * F / p.k - c2) / r.creep_tau[1]
        else:
            dc1 = dc2 = 0.0
        dys = w_s * (x + q + c1 + c2 - ys) if w_s > 0 else 0.0
        return [v, acc, dz, dq, dqd, dua, dys, dc1, dc2]

    return f


def reference_open_loop(p, r, u_samples, fs):
    """solve_ivp per control interval with the held voltage (ZOH) and the IO delay"""
    f = reference_rhs(p, r)
    s = np.zeros(9)
    xs = np.empty(len(u_samples))
    d = r.delay_samples
    held = np.concatenate([np.full(d, p.u_min), u_samples])[: len(u_samples)]
    held = np.clip(held, p.u_min, p.u_max)
    dt = 1.0 / fs
    for k, u in enumerate(held):
        xs[k] = s[0] + s[3] + s[7] + s[8]
        sol = solve_ivp(f, (0.0, dt), s, args=(u,), method="DOP853", rtol=1e-11, atol=1e-16)
        s = sol.y[:, -1]
    return held, xs


@pytest.mark.parametrize("variant", ["bare", "twin", "creep-no-mode-no-sensor"])
def test_open_loop_matches_solve_ivp(variant):
    fs = 20e3
    n = 1600  # 80 ms: covers several reversals of the 20 Hz / 16 Hz excitation
    if variant == "twin":
        stage = ps.digital_twin(noise_rms=0.0, adc_bits=0, dac_bits=0)
    elif variant == "bare":
        stage = ps.digital_twin(ideal=True)
    else:  # each switch on its own: creep on (fast time constants, so that it acts within the run),
        # the amplifier lag on, the second mode and the sensor lag off
        stage = ps.digital_twin(noise_rms=0.0, adc_bits=0, dac_bits=0, mode2_kappa=0.0, sensor_bandwidth=0.0,
                                creep_amplitude=0.2, creep_tau=(0.01, 0.05))
    sig = ps.paper_multi()
    res = ps.simulate(stage, excitation=sig, duration=n / fs, fs=fs, substeps=10)
    held, x_ref = reference_open_loop(stage.true_params("x"), stage.realism, sig(res.t), fs)
    np.testing.assert_allclose(res.u[:, 0], held, rtol=0, atol=1e-15)
    span = x_ref.max() - x_ref.min()
    assert span > 10e-6
    assert np.max(np.abs(res.x[:, 0] - x_ref)) <= 1e-6 * span


def test_switched_off_items_hold_their_states():
    """a run continued from a state (x0) whose second-mode and creep states are not at rest: with
    those items switched off, the states stay exactly where they are"""
    from piezostage.models._kernels import SC1, SC2, SQ, SQD

    stage = ps.digital_twin(ideal=True)
    x0 = np.zeros((1, 9))
    x0[0, [SQ, SQD, SC1, SC2]] = [1e-7, 3e-4, 2e-7, -1e-7]
    res = ps.simulate(stage, excitation=2.0, duration=0.01, x0=x0)
    for j, value in ((SQ, 1e-7), (SQD, 0.0), (SC1, 2e-7), (SC2, -1e-7)):
        assert np.all(res.state[:, 0, j] == value)
    np.testing.assert_allclose(res.x[:, 0] - res.state[:, 0, 0], 2e-7, rtol=0, atol=1e-20)


def test_one_sample_delay_and_zoh():
    stage = ps.digital_twin(noise_rms=0.0, dac_bits=0)
    u = np.linspace(0.0, 1.0, 20)
    res = ps.simulate(stage, excitation=u, duration=20 / 20e3)
    assert res.u[0, 0] == 0.0
    np.testing.assert_allclose(res.u[1:, 0], u[:-1])
    ideal = ps.simulate(stage.ideal(), excitation=u, duration=20 / 20e3)
    np.testing.assert_allclose(ideal.u[:, 0], u)


def test_saturation_and_dac_quantisation():
    stage = ps.digital_twin(noise_rms=0.0, delay_samples=0)
    u = np.array([-1.0, 0.1234567, 9.0, 7.5])
    res = ps.simulate(stage, excitation=u, duration=4 / 20e3)
    lsb = 10.0 / 2**16
    assert res.u[0, 0] == 0.0 and res.u[2, 0] == pytest.approx(7.5, abs=lsb)
    assert res.u[1, 0] == pytest.approx(round(0.1234567 / lsb) * lsb, abs=1e-15)


def test_noise_is_seeded_and_adc_quantised():
    stage = ps.digital_twin()
    a = ps.simulate(stage, excitation=ps.paper_sine(), duration=0.01, seed=3)
    b = ps.simulate(stage, excitation=ps.paper_sine(), duration=0.01, seed=3)
    c = ps.simulate(stage, excitation=ps.paper_sine(), duration=0.01, seed=4)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)
    lsb = 100e-6 / 2**16
    np.testing.assert_allclose(a.y / lsb, np.round(a.y / lsb), atol=1e-6)
    resid = a.y[:, 0] - a.x[:, 0]
    assert 1.5e-9 < np.std(resid[50:]) < 3.0e-9


def test_xy_coupling_moves_the_idle_axis():
    stage = ps.digital_twin(noise_rms=0.0)
    res = ps.simulate(stage, excitation={"x": ps.paper_sine(), "y": 0.0}, axis=("x", "y"), duration=0.2)
    xx, xy = res.x[:, 0], res.x[:, 1]
    # the idle Y axis is pushed by kappa_xy * k * x_X: about 1 % of X's motion, times its own static gain
    ratio = np.max(np.abs(xy)) / np.max(np.abs(xx))
    assert 0.003 < ratio < 0.03
    alone = ps.simulate(stage.replace(realism=stage.realism.replace(coupling_xy=0.0)),
                        excitation={"x": ps.paper_sine(), "y": 0.0}, axis=("x", "y"), duration=0.2)
    assert np.max(np.abs(alone.x[:, 1])) == 0.0


def _pid(fs=20e3, ff=True):
    return ps.PID(ps.PIDGains(fs=fs, ki=2.0e7, feedforward=StageParams() if ff else None))


def test_reset_gives_identical_runs_and_step_matches_loop():
    stage = ps.digital_twin()
    ctrl = _pid()
    ref = ps.sine_reference(10.0)
    a = ps.simulate(stage, controller=ctrl, reference=ref, duration=0.05, seed=1)
    b = ps.simulate(stage, controller=ctrl, reference=ref, duration=0.05, seed=1)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.y, b.y)
    # the Python step() on the recorded measurements reproduces the compiled loop's commands
    ctrl.reset()
    rr = ref.sample(a.n_steps, 1 / 20e3)
    cmds = np.array([ctrl.step(a.y[k, 0], *rr[k]) for k in range(a.n_steps)])
    lsb = 10.0 / 2**16
    held = np.clip(np.round(np.clip(cmds, 0, 7.5) / lsb) * lsb, 0, 7.5)
    np.testing.assert_allclose(a.u[1:, 0], held[:-1], atol=1e-12)


def test_batched_equals_looped():
    base = StageParams()
    rng = np.random.default_rng(0)
    plants = [base.replace(m=base.m * (1 + 0.1 * rng.standard_normal()), k=base.k * (1 + 0.05 * rng.standard_normal()))
              for _ in range(5)]
    ctrl = _pid()
    realism = Realism.ideal().replace(delay_samples=1, amp_bandwidth=3e3)
    ref = ps.sine_reference(5.0)
    batch = ps.simulate_batch(plants, ctrl, reference=ref, duration=0.05, realism=realism, chunk=2)
    for b, p in enumerate(plants):
        single = ps.simulate(Stage(x=p, realism=realism), controller=ctrl, reference=ref, duration=0.05)
        np.testing.assert_allclose(batch.x[:, b], single.x[:, 0], rtol=0, atol=1e-18)
        np.testing.assert_array_equal(batch.u[:, b], single.u[:, 0])


@pytest.mark.parametrize("kw,match", [
    (dict(duration=-1.0), "duration"), (dict(duration=math.nan), "duration"), (dict(duration=0.5, fs=500.0), "fs"),
    (dict(duration=0.5, fs=math.inf), "fs"), (dict(duration=0.5, axis="w"), "axis"),
    (dict(duration=0.5, substeps=0), "substeps"), (dict(duration=0.5, fs=1e3, substeps=1), "substeps"),
])
def test_bad_arguments(kw, match):
    with pytest.raises(ParameterError, match=match):
        ps.simulate(ps.digital_twin(), excitation=ps.paper_sine(), **kw)


def test_excitation_checks():
    with pytest.raises(ParameterError, match="excitation"):
        ps.simulate(ps.digital_twin(), excitation=[0.0, math.nan, 1.0], duration=3 / 20e3)
    with pytest.raises(ParameterError, match="either"):
        ps.simulate(ps.digital_twin(), duration=0.1)


def test_divergence_is_reported():
    # a destabilising positive-feedback gain drives the loop away: the boundary raises, no NaN escapes
    ctrl = ps.PID(ps.PIDGains(fs=20e3, kp=-5e7, u_min=-1e6, u_max=1e6))
    big = StageParams(u_min=-1e6, u_max=1e6)
    with pytest.raises(SimulationError, match="step"):
        ps.simulate(big, controller=ctrl, reference=1e-6, duration=0.5)
