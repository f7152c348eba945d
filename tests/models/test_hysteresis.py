"""Tests of the hysteresis families (piezostage.models.hysteresis).

Reference values come from independent integrations (scipy solve_ivp) and from exact identities
(P1 boundedness, P2 closed form, rate independence, Gamma^-1 o Gamma = id). Runs in well under 60 s.
"""

from __future__ import annotations


import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from piezostage.errors import ParameterError, SimulationError
from piezostage.models.hysteresis import (BoucWen, BoucWenOscillatorParams, BoucWenParams, HFMParams,
                                          HysteresisFriction, HysteresisModel, PIParams, PrandtlIshlinskii,
                                          default_thresholds, fit_direct_inverse, fit_prandtl_ishlinskii,
                                          pi_step, play_outputs, simulate_oscillator,
                                          simulate_oscillator_states, z_closed_form)
from piezostage.models.params import StageParams

HYP = settings(max_examples=60, deadline=None)


def _smooth_path(points, T):
    """x(t) through ``points`` at t = k*T, monotone (half-cosine) between consecutive points [m]"""
    points = np.asarray(points, dtype=float)

    def x_and_dx(t):
        k = min(int(t // T), len(points) - 2)
        tau = (t - k * T) / T
        a, b = points[k], points[k + 1]
        x = a + (b - a) * 0.5 * (1.0 - np.cos(np.pi * tau))
        dx = (b - a) * 0.5 * np.pi / T * np.sin(np.pi * tau)
        return x, dx

    return x_and_dx


def _hfm_ode(points, T, sigma0, sigma1, z0):
    """z at the path points by integrating dz/dt = sigma0 x' - sigma1 |x'| z in time (solve_ivp)"""
    path = _smooth_path(points, T)

    def rhs(t, z):
        _, dx = path(t)
        return [sigma0 * dx - sigma1 * abs(dx) * z[0]]

    t_eval = np.arange(len(points)) * T
    # integrate segment by segment (the right side has a kink at every reversal)
    z = [z0]
    for k in range(len(points) - 1):
        sol = solve_ivp(rhs, (t_eval[k], t_eval[k + 1]), [z[-1]], method="DOP853", rtol=1e-12, atol=1e-18)
        z.append(sol.y[0, -1])
    return np.array(z)


# ------------------------------------------------------------------------------------------------
# hysteresis-friction z-model
# ------------------------------------------------------------------------------------------------
@HYP
@given(x=st.lists(st.floats(-3e-4, 3e-4, allow_nan=False), min_size=1, max_size=60),
       z0=st.floats(-1e-4, 1e-4), sigma1=st.floats(1e3, 1e6))
def test_hfm_p1_bounded(x, z0, sigma1):
    hf = HysteresisFriction(HFMParams(sigma0=1.0, sigma1=sigma1, beta0=1.0), z0=z0)
    z = hf.simulate_z(x)
    bound = max(abs(z0), 1.0 / sigma1)
    assert np.all(np.abs(z) <= bound * (1 + 1e-12))


@pytest.mark.parametrize("z_r", [0.0, 1.5e-5, -2e-5, 3e-5])
def test_hfm_p2_closed_form_vs_time_integration_two_speeds(z_r):
    sigma0, sigma1 = 1.0, 5e4
    x_r, x_end = 10e-6, 60e-6           # 50 um = 2.5 saturation lengths
    xs = np.linspace(x_r, x_end, 11)
    ref = z_closed_form(xs, x_r=x_r, z_r=z_r, sigma0=sigma0, sigma1=sigma1)
    for T in (1e-4, 2.0):               # 20000x apart in speed
        z = _hfm_ode([x_r, x_end], T, sigma0, sigma1, z_r)
        assert z[-1] == pytest.approx(ref[-1], abs=1e-12 * 2e-5)
        # the intermediate points, reached along the same monotone path at that speed
        path = _smooth_path([x_r, x_end], T)
        t_mid = [T * np.arccos(1 - 2 * (xm - x_r) / (x_end - x_r)) / np.pi for xm in xs]

        def rhs(t, zz):
            _, dx = path(t)
            return [sigma0 * dx - sigma1 * abs(dx) * zz[0]]

        sol = solve_ivp(rhs, (0.0, T), [z_r], t_eval=t_mid, method="DOP853", rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(sol.y[0], ref, rtol=0, atol=1e-11 * 2e-5)
    # downward stretch: s = -1
    down = z_closed_form(x_r - 1e-3, x_r=x_r, z_r=z_r, sigma0=sigma0, sigma1=sigma1)
    assert down == pytest.approx(-sigma0 / sigma1, rel=1e-12)


def test_hfm_operator_matches_time_integration_on_reversing_path():
    rng = np.random.default_rng(1)
    pts = np.concatenate(([0.0], np.cumsum(rng.choice([-1, 1], 12) * rng.uniform(2e-6, 6e-5, 12))))
    p = HFMParams.from_stage(StageParams())
    for T in (1e-3, 0.5):
        z_ode = _hfm_ode(pts, T, p.sigma0, p.sigma1, 0.0)
        z_op = HysteresisFriction(p, x0=pts[0]).simulate_z(pts[1:])
        np.testing.assert_allclose(z_op, z_ode[1:], rtol=0, atol=1e-10 * p.z_sat)
    # the force output is beta0*z
    f = HysteresisFriction(p, x0=pts[0]).simulate(pts[1:])
    np.testing.assert_allclose(f, p.beta0 * z_op, rtol=1e-15)


def test_hfm_exact_per_increment_and_sigma1_zero():
    p = HFMParams()
    hf = HysteresisFriction(p, x0=5e-6, z0=-1e-5)
    z_one = hf.simulate_z([45e-6])[-1]
    z_many = hf.simulate_z(np.linspace(5e-6, 45e-6, 401)[1:])[-1]
    ref = z_closed_form(45e-6, x_r=5e-6, z_r=-1e-5, sigma0=p.sigma0, sigma1=p.sigma1)
    assert z_one == pytest.approx(ref, rel=1e-13)
    assert z_many == pytest.approx(ref, rel=1e-12)
    lin = HysteresisFriction(HFMParams(sigma0=2.0, sigma1=0.0, beta0=1.0))
    np.testing.assert_allclose(lin.simulate_z([1e-6, -3e-6]), [2e-6, -6e-6], rtol=1e-14)


# ------------------------------------------------------------------------------------------------
# rate independence and step == simulate, every family
# ------------------------------------------------------------------------------------------------
def _families():
    pi = PrandtlIshlinskii(PIParams(p0=0.8, weights=(0.3, 0.2, 0.1, 0.05), thresholds=(0.0, 0.5, 1.2, 2.0)))
    return [
        ("hfm", HysteresisFriction(HFMParams(sigma1=1.0, sigma0=1.0, beta0=3.0)), 1.0),
        ("bw1", BoucWen(BoucWenParams(alpha=1.0, beta=0.8, gamma=0.6, delta=-0.2)), 1.0),
        ("bw2", BoucWen(BoucWenParams(alpha=1.0, beta=0.5, gamma=0.5, delta=0.2, nu=2.0), substeps=64), 1.0),
        ("pi", pi, 1.0),
    ]


@HYP
@given(w=st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=2, max_size=25),
       refine=st.integers(2, 7))
def test_rate_independence_resampled_path(w, refine):
    w = np.asarray(w)
    # the same path sampled `refine` times more finely (linear in between): same output at shared points
    fine = np.concatenate([np.linspace(a, b, refine + 1)[1:] for a, b in zip(np.r_[0.0, w[:-1]], w)])
    for name, model, _ in _families():
        coarse_out = model.simulate(w)
        fine_out = model.simulate(fine)[refine - 1::refine]
        tol = 1e-7 if name == "bw2" else 1e-12   # bw2 is RK4, the others are exact per increment
        np.testing.assert_allclose(fine_out, coarse_out, rtol=tol, atol=tol, err_msg=name)


@pytest.mark.parametrize("name, model, _", _families())
def test_step_equals_simulate_and_state_is_not_mutated(name, model, _):
    assert isinstance(model, HysteresisModel)
    w = np.array([0.4, 1.7, -0.3, 0.9, 0.1, 2.5, -2.0])
    state = model.init_state()
    outs = []
    for wk in w:
        before = state.copy()
        y, new = model.step(state, wk)
        assert np.array_equal(state, before) and new is not state
        outs.append(y)
        state = new
    np.testing.assert_allclose(outs, model.simulate(w), rtol=1e-14, atol=1e-14)
    # resuming from a state equals the continuous run
    half = len(w) // 2
    s = model.init_state()
    for wk in w[:half]:
        _, s = model.step(s, wk)
    np.testing.assert_allclose(model.simulate(w[half:], state=s), model.simulate(w)[half:], rtol=1e-14, atol=1e-14)


# ------------------------------------------------------------------------------------------------
# Bouc-Wen z-operator
# ------------------------------------------------------------------------------------------------
def _bw_ode_in_y(p: BoucWenParams, y_pts, z0):
    """z at the points y_pts by integrating dz/dy along each monotone stretch (solve_ivp)"""
    z = [z0]
    for a, b in zip(y_pts[:-1], y_pts[1:]):
        s = np.sign(b - a)

        def rhs(y, zz, s=s):
            zv = zz[0]
            return [p.alpha - p.beta * (p.gamma * s * abs(zv) ** (p.nu - 1) * zv + p.delta * abs(zv) ** p.nu)]

        sol = solve_ivp(rhs, (a, b), [z[-1]], method="DOP853", rtol=1e-12, atol=1e-12)
        z.append(sol.y[0, -1])
    return np.array(z)


@pytest.mark.parametrize("params", [BoucWenParams(),
                                    BoucWenParams(gamma=0.5, delta=0.5),
                                    BoucWenParams(gamma=-0.2, delta=0.9),
                                    BoucWenParams(nu=2.0, beta=1e3 / 60.0, gamma=0.6, delta=0.3),
                                    BoucWenParams(nu=1.5, beta=1e3 / 8.0, gamma=0.6, delta=0.3)])
def test_bouc_wen_operator_vs_solve_ivp(params):
    rng = np.random.default_rng(7)
    pts = np.concatenate(([0.0], np.cumsum(rng.choice([-1, 1], 10) * rng.uniform(1e-5, 2e-3, 10))))
    z_ref = _bw_ode_in_y(params, pts, 0.0)
    z = BoucWen(params, substeps=16).simulate(pts[1:])
    scale = np.max(np.abs(z_ref))
    tol = 1e-10 if params.nu == 1.0 else 1e-7
    np.testing.assert_allclose(z, z_ref[1:], rtol=0, atol=tol * scale)


def test_bouc_wen_nu1_closed_form_equals_rk4():
    p = BoucWenParams()
    y = np.array([1e-3, -5e-4, 1.5e-3, 1.2e-3, -2e-3])
    exact = BoucWen(p).simulate(y)
    # the RK4 path with nu = 1 forced through the general kernel
    from piezostage.models.hysteresis import _kernels as K
    z, prev, rk = 0.0, 0.0, []
    for yk in y:
        z = K.bw_increment_rk4(z, yk - prev, p.alpha, p.beta, p.gamma, p.delta, 1.0, 2000)
        prev = yk
        rk.append(z)
    np.testing.assert_allclose(exact, rk, rtol=1e-11)


# ------------------------------------------------------------------------------------------------
# Bouc-Wen oscillator
# ------------------------------------------------------------------------------------------------
def _osc_ivp(p: BoucWenOscillatorParams, ufun, t, x0=(0.0, 0.0, 0.0)):
    def rhs(tt, x):
        y, v, z = x
        az = abs(z)
        dz = p.alpha * v - p.beta * (p.gamma * abs(v) * az ** (p.nu - 1) * z + p.delta * v * az ** p.nu)
        return [v, (ufun(tt) - p.c_L * v - p.k_L * y - z) / p.m_L, dz]

    sol = solve_ivp(rhs, (t[0], t[-1]), list(x0), t_eval=t, method="DOP853", rtol=1e-11, atol=1e-14,
                    max_step=2e-4)
    return sol.y.T


def test_oscillator_vs_solve_ivp_periodic_input():
    p = BoucWenOscillatorParams()
    fs, n = 750.0, 750                                  # 1 s: 20 Hz and 45 Hz are whole periods
    t = np.arange(n) / fs
    ufun = lambda tt: 40.0 * np.sin(2 * np.pi * 20 * tt) + 25.0 * np.sin(2 * np.pi * 45 * tt + 1.0)  # noqa: E731
    X = simulate_oscillator_states(p, ufun(t), fs, periodic=True)
    ref = _osc_ivp(p, ufun, t)
    y_scale = np.max(np.abs(ref[:, 0]))
    assert y_scale > 3e-4                               # reaches the nonlinear regime
    # RK4 at 15 kHz, steps split at the |y'| and |z| kinks: ~2e-8 relative (1.5e-5 without the split)
    np.testing.assert_allclose(X[:, 0], ref[:, 0], rtol=0, atol=2e-7 * y_scale)
    np.testing.assert_allclose(X[:, 2], ref[:, 2], rtol=0, atol=2e-7 * np.max(np.abs(ref[:, 2])))
    y = simulate_oscillator(p, ufun(t), fs, periodic=True)
    assert np.array_equal(y, X[:, 0])


def test_oscillator_vs_solve_ivp_cubic_input_and_x0():
    p = BoucWenOscillatorParams(nu=1.5, beta=1e3 / 8.0)
    fs = 3000.0                                         # smooth input, oversampled for the spline
    t = np.arange(1500) / fs
    ufun = lambda tt: 60.0 * np.sin(2 * np.pi * 7 * tt) * (1 - np.exp(-tt / 0.05)) + 5.0 * tt  # noqa: E731
    x0 = (2e-5, -1e-3, 0.5)
    y = simulate_oscillator(p, ufun(t), fs, upsample=5, x0=x0)
    ref = _osc_ivp(p, ufun, t, x0)
    np.testing.assert_allclose(y, ref[:, 0], rtol=0, atol=2e-8 * np.max(np.abs(ref[:, 0])))


def test_oscillator_band_limited_interpolation_keeps_samples():
    from piezostage.models.hysteresis.bouc_wen import _half_step_input
    rng = np.random.default_rng(3)
    for n in (64, 65):
        u = rng.normal(size=n)
        fine = _half_step_input(u, 8, True)
        np.testing.assert_allclose(fine[::8], u, atol=1e-12)
        fine_c = _half_step_input(u, 8, False)
        np.testing.assert_allclose(fine_c[::8], u, atol=1e-12)


def test_oscillator_validation_and_divergence():
    p = BoucWenOscillatorParams()
    with pytest.raises(ParameterError, match="fs"):
        simulate_oscillator(p, np.zeros(10), -1.0)
    with pytest.raises(ParameterError, match="x0"):
        simulate_oscillator(p, np.zeros(10), 750.0, x0=[0.0, 0.0])
    with pytest.raises(ParameterError, match="u"):
        simulate_oscillator(p, [0.0, np.nan, 0.0, 0.0], 750.0)
    with pytest.raises(SimulationError, match="non-finite"):
        # an unstable oscillator (negative total stiffness) diverges
        simulate_oscillator(BoucWenOscillatorParams(k_L=-1e9), np.full(20000, 1.0), 750.0, upsample=1)


def _benchmark(shared_data):
    path = shared_data / "boucwen" / "boucwen_train_forgione.npz"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    d = np.load(path)
    return d["u"], d["y"], float(d["fs"]), int(d["period_len"])


def test_oscillator_reproduces_benchmark_training_record(shared_data):
    u, y, fs, P = _benchmark(shared_data)
    p = BoucWenOscillatorParams()
    # one warm-up period (the record is steady state: one extra period was removed when generated)
    u_ext = np.concatenate((u[:P], u))
    ys = simulate_oscillator(p, u_ext, fs, periodic=True)[P:]
    r = ys - y
    rms_all = np.sqrt(np.mean(r ** 2))
    rms_core = np.sqrt(np.mean(r[200:] ** 2))       # the record's first ~100 samples carry a filter edge
    assert 7.0e-6 < rms_core < 7.6e-6               # SOURCE.md: 7.37e-6 m, the added noise
    assert rms_all < 7.8e-6
    per_period = np.sqrt(np.mean(r[200:].reshape(-1)[: 4 * P].reshape(4, P) ** 2, axis=1))
    assert np.ptp(per_period) < 0.5e-6               # flat over the periods
    # a 3 % error in alpha is clearly visible above the noise floor (the test can fail)
    ys_bad = simulate_oscillator(BoucWenOscillatorParams(alpha=5e4 * 1.03), u_ext, fs, periodic=True)[P:]
    assert np.sqrt(np.mean((ys_bad - y)[200:] ** 2)) > 2 * rms_core


# ------------------------------------------------------------------------------------------------
# Prandtl-Ishlinskii
# ------------------------------------------------------------------------------------------------
def _random_pi(rng, n=10, zero_first=True):
    r = np.sort(rng.uniform(0.05, 3.0, n))
    if zero_first:
        r[0] = 0.0
    return PIParams(p0=rng.uniform(0.3, 1.5), weights=rng.uniform(0.0, 0.6, n), thresholds=r)


def _random_path(rng, n=3000, lo=0.0, hi=7.5):
    # random reversals at random amplitudes, linear in between, sampled irregularly
    pts = rng.uniform(lo, hi, 80)
    return np.interp(np.linspace(0, 79, n), np.arange(80), pts)


def test_pi_play_operator_definition():
    r = 0.5
    pi = PrandtlIshlinskii(PIParams(p0=0.0, weights=(1.0,), thresholds=(r,)))
    w = np.array([0.2, 1.0, 0.9, 0.3, -1.0, -0.6, 2.0])
    f, expect = 0.0, []
    for wk in w:
        f = max(wk - r, min(wk + r, f))
        expect.append(f)
    np.testing.assert_array_equal(pi.simulate(w), expect)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pi_inverse_identity(seed):
    rng = np.random.default_rng(seed)
    pi = PrandtlIshlinskii(_random_pi(rng, zero_first=seed != 1))
    w = _random_path(rng)
    inv = pi.inverse()
    w_rec = inv.simulate(pi.simulate(w))
    assert np.max(np.abs(w_rec - w)) < 1e-12
    # and the other way round: Gamma o Gamma^-1 = id
    y = _random_path(rng, lo=0.0, hi=10.0)
    assert np.max(np.abs(pi.simulate(inv.simulate(y)) - y)) < 1e-12


def test_pi_inverse_with_reachable_initial_states():
    rng = np.random.default_rng(5)
    pi0 = PrandtlIshlinskii(_random_pi(rng))
    history = _random_path(rng, n=400)
    s = pi0.init_state()
    for wk in history:
        _, s = pi0.step(s, wk)
    pi = PrandtlIshlinskii(pi0.params, states0=s)
    w = _random_path(rng)
    assert np.max(np.abs(pi.inverse().simulate(pi.simulate(w)) - w)) < 1e-12
    # wrong (zero) inverse states break the identity at first: the test of the states can fail
    inv_zero = PrandtlIshlinskii(pi.inverse().params)
    assert np.max(np.abs(inv_zero.simulate(pi.simulate(w)) - w)) > 1e-6


def test_pi_inverse_formula_and_double_inverse():
    # METHOD §5 B3 with p0 = 1, p = (0.5, 0.25), r = (1, 2)
    pi = PrandtlIshlinskii(PIParams(p0=1.0, weights=(0.5, 0.25), thresholds=(1.0, 2.0)))
    inv = pi.inverse().params
    assert inv.p0 == pytest.approx(1.0)
    np.testing.assert_allclose(inv.weights, [-0.5 / (1.5 * 1.0), -0.25 / (1.75 * 1.5)], rtol=1e-15)
    np.testing.assert_allclose(inv.thresholds, [1.0, 2.0 + 0.5 * 1.0], rtol=1e-15)
    np.testing.assert_allclose(inv.thresholds, pi.params.loading_curve(np.array([1.0, 2.0])), rtol=1e-15)
    back = pi.inverse().inverse().params
    assert back.p0 == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(back.weights, pi.params.weights, rtol=1e-13)
    np.testing.assert_allclose(back.thresholds, pi.params.thresholds, rtol=1e-13)


def test_pi_not_invertible_and_validation():
    with pytest.raises(ParameterError, match="not invertible"):
        PrandtlIshlinskii(PIParams(p0=1.0, weights=(-1.5,), thresholds=(1.0,))).inverse()
    with pytest.raises(ParameterError, match="strictly increasing"):
        PIParams(p0=1.0, weights=(1.0, 1.0), thresholds=(2.0, 1.0))
    with pytest.raises(ParameterError, match=">= 0"):
        PIParams(p0=1.0, weights=(1.0,), thresholds=(-1.0,))
    with pytest.raises(ParameterError, match="same length"):
        PIParams(p0=1.0, weights=(1.0, 2.0), thresholds=(1.0,))
    with pytest.raises(ParameterError, match="states0"):
        PrandtlIshlinskii(PIParams(p0=1.0, weights=(1.0,), thresholds=(1.0,)), states0=(0.0, 0.0))
    pi = PrandtlIshlinskii(PIParams(p0=1.0, weights=(1.0,), thresholds=(1.0,)))
    with pytest.raises(ParameterError, match="w must be finite"):
        pi.simulate([0.0, np.inf])
    with pytest.raises(ParameterError, match="state"):
        pi.step(np.zeros(3), 0.0)
    with pytest.raises(ParameterError, match="sigma0"):
        HFMParams(sigma0=0.0)
    with pytest.raises(ParameterError, match="nu"):
        BoucWenParams(nu=0.5)


@nb.njit(cache=False)
def _kernel_using_pi_step(p0, weights, thresholds, states, w):
    out = np.empty_like(w)
    for k in range(w.shape[0]):
        out[k] = pi_step(p0, weights, thresholds, states, w[k])
    return out


def test_pi_step_callable_from_numba_kernel():
    rng = np.random.default_rng(4)
    pi = PrandtlIshlinskii(_random_pi(rng))
    w = _random_path(rng, n=500)
    p0, pw, pr = pi.params.arrays()
    states = pi.init_state()
    out = _kernel_using_pi_step(p0, pw, pr, states, w)
    np.testing.assert_array_equal(out, pi.simulate(w))
    np.testing.assert_array_equal(states, pi.play_outputs(w)[-1])


def _exciting_path(n=4000, lo=0.5, hi=7.0):
    # 1 Hz-like cycles whose amplitude shrinks and grows: reversals at many levels (minor loops)
    t = np.linspace(0.0, 8.0, n)
    amp = 0.5 * (hi - lo) * (0.55 + 0.45 * np.cos(2 * np.pi * t / 8.0))
    return 0.5 * (hi + lo) + amp * np.sin(2 * np.pi * t) - (0.5 * (hi - lo) - amp) * 0.3


def test_fit_prandtl_ishlinskii_recovers_weights():
    w = _exciting_path()
    r = default_thresholds(w, 10)
    assert r[0] == 0.0 and r[-1] == pytest.approx(9 * np.ptp(w) / 20)
    rng = np.random.default_rng(11)
    weights = rng.uniform(0.05, 0.5, 10)
    weights[0] = 0.0                                    # r_0 = 0 duplicates the linear term
    true = PrandtlIshlinskii(PIParams(p0=0.7, weights=weights, thresholds=r))
    y = true.simulate(w) + 0.25
    fit, off = fit_prandtl_ishlinskii(w, y, n_operators=10)
    assert off == pytest.approx(0.25, abs=1e-9)
    assert fit.params.p0 == pytest.approx(0.7, rel=1e-8)
    np.testing.assert_allclose(fit.params.weights, weights, atol=1e-8)
    np.testing.assert_allclose(fit.simulate(w) + off, y, atol=1e-9)
    # unconstrained and without offset on offset-free data gives the same
    fit2, off2 = fit_prandtl_ishlinskii(w, y - 0.25, thresholds=r, nonnegative=False, offset=False)
    assert off2 == 0.0
    np.testing.assert_allclose(fit2.params.weights, weights, atol=1e-8)


def test_fit_direct_inverse_recovers_inverse_weights():
    w = _exciting_path()
    r = default_thresholds(w, 8)
    inv_weights = -np.linspace(0.02, 0.1, 8)
    inv_weights[0] = 0.0
    true_inv = PrandtlIshlinskii(PIParams(p0=1.4, weights=inv_weights, thresholds=r))
    u = true_inv.simulate(w) - 0.1
    fit, off = fit_direct_inverse(w, u, n_operators=8)
    assert off == pytest.approx(-0.1, abs=1e-9)
    assert fit.params.p0 == pytest.approx(1.4, rel=1e-9)
    np.testing.assert_allclose(fit.params.weights, inv_weights, atol=1e-9)
    # a nonnegative fit cannot represent negative weights: the residual is visibly larger
    fit_nn, off_nn = fit_prandtl_ishlinskii(w, u, n_operators=8)
    assert np.std(fit_nn.simulate(w) + off_nn - u) > 1e-3


def test_fit_of_forward_model_then_inverse_compensates():
    # identification -> analytic inverse -> compensation, end to end on noise-free data
    rng = np.random.default_rng(2)
    w = _exciting_path()
    true = PrandtlIshlinskii(PIParams(p0=0.9, weights=rng.uniform(0.05, 0.3, 10),
                                      thresholds=default_thresholds(w, 10)))
    fit, off = fit_prandtl_ishlinskii(w, true.simulate(w))
    target = _exciting_path(lo=1.0, hi=9.0) * 1.2
    u = fit.inverse().simulate(target - off)
    np.testing.assert_allclose(true.simulate(u), target, atol=1e-8)


def test_play_outputs_shape_and_fit_validation():
    w = np.linspace(0.0, 1.0, 50)
    F = play_outputs(w, [0.0, 0.1, 0.3])
    assert F.shape == (50, 3)
    np.testing.assert_allclose(F[:, 0], w)
    with pytest.raises(ParameterError, match="span"):
        default_thresholds(np.ones(10), 5)
    with pytest.raises(ParameterError, match="same shape"):
        fit_prandtl_ishlinskii(w, w[:-1])
