"""The baselines of METHOD §5 (B1 PID + feedforward, B2 SMC, B2-sign, B3 SMC + inverse PI): the
conformance kit, the design rules, B1's margins checked independently with python-control, and the
closed loops on the full-realism digital twin at 20 kHz against the ranges of METHOD §6.6."""

import math
import types

import control as ct
import numpy as np
import pytest
from piezostage.testing import check_controller

import piezostage as ps
from piezostage.controllers import baselines
from piezostage.controllers.baselines import design_pid, design_plant, design_smc, pid_margins
from piezostage.tuning import design_smc_pi, pi_record
from piezostage.controllers.smc import SMC, SMCPI, SMCGains, SMCPIGains
from piezostage.errors import DesignError, ParameterError

FS = 20e3


#: METHOD §5's B1 as written: K_P = K_D = 0, no notch (the default design_pid is the strong B1)
AS_WRITTEN = dict(kd=0.0, notch=False)


@pytest.fixture(scope="module")
def pid_gains(twin):
    return design_pid(twin, fs=FS, **AS_WRITTEN)


@pytest.fixture(scope="module")
def smc_gains(twin):
    return design_smc(twin, fs=FS)


@pytest.fixture(scope="module")
def smc_pi_gains(twin):
    # the 1 Hz open-loop experiment on the twin over the operating range of the references
    return design_smc_pi(twin, fs=FS, span=(10e-6, 40e-6))


# -- conformance kit -------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["pid", "smc", "smc-sign", "smc-pi"])
def test_conformance_kit(which, pid_gains, smc_gains, smc_pi_gains):
    make = {"pid": lambda: ps.PID(pid_gains), "smc": lambda: SMC(smc_gains),
            "smc-sign": lambda: SMC(smc_gains.replace(phi=0.0)), "smc-pi": lambda: SMCPI(smc_pi_gains)}[which]
    info = check_controller(make)
    assert info["derived_derivative_error_V"] < info["zero_derivative_error_V"]


# -- B2 / B3 rules and kernel ------------------------------------------------------------------------
def test_smc_rules_at_20khz(smc_gains, twin):
    g = smc_gains
    p = twin.nominal_params("x")
    ws = 2 * math.pi * 400.0
    assert g.lambda1 == pytest.approx(math.sqrt(2) * ws) and g.lambda0 == pytest.approx(ws * ws)
    assert g.K == pytest.approx(1.2 * p.beta0 * p.sigma0 / (p.sigma1 * p.m)) and g.K == pytest.approx(320.0)
    assert g.phi == pytest.approx(g.K / FS / 0.1) and g.layer_gain == pytest.approx(2000.0)
    assert g.observer_pole == pytest.approx(2 * math.pi * 2000.0)
    assert design_smc(twin, fs=FS, sign=True).phi == 0.0
    assert design_smc_pi(twin, fs=FS, record=pi_record(twin, fs=FS)).smc.K == pytest.approx(0.3 * 320.0)


@pytest.mark.parametrize("fs", [10e3, 50e3])
def test_smc_rules_scale_with_the_rate(twin, fs):
    g = design_smc(twin, fs=fs)
    assert g.observer_pole / fs <= 1.0 and g.observer_pole >= 4 * math.sqrt(g.lambda0) - 1e-9
    assert g.layer_gain / fs == pytest.approx(0.1)
    lag = design_plant(twin, fs=fs).tau_loop
    assert g.surface_bandwidth == pytest.approx(400.0 * min(1.0, 145e-6 / lag))
    assert g.surface_bandwidth < 400.0 if fs < 20e3 else g.surface_bandwidth == pytest.approx(400.0)


def test_forced_smc_bandwidth_breaking_the_observer_rule_is_refused(twin):
    with pytest.raises(DesignError, match=r"p_o\*T_s <= 1"):
        design_smc(twin, fs=10e3, bandwidth=1000.0)
    assert design_smc(twin, fs=10e3, bandwidth=300.0).surface_bandwidth == pytest.approx(300.0)


def _smc_reference(g: SMCGains, y, r, rd, rdd):
    """independent Python implementation of B2 (module docstring of controllers/smc.py)"""
    p = g.model
    dt = 1.0 / g.fs
    x1, x2, integ, sat, out = y[0], 0.0, 0.0, 0.0, []
    for k in range(len(y)):
        nu = y[k] - x1
        x1, x2 = x1 + dt * (x2 + 2 * g.observer_pole * nu), x2 + dt * g.observer_pole**2 * nu
        e, ed = y[k] - r[k], x2 - rd[k]
        if not ((sat > 0 and e < 0) or (sat < 0 and e > 0)):
            integ += dt * e
        s = ed + g.lambda1 * e + g.lambda0 * integ
        sw = np.clip(s / g.phi, -1, 1) if g.phi > 0 else np.sign(s)
        v = rdd[k] - g.lambda1 * ed - g.lambda0 * e - g.K * sw
        w = (p.m * v + p.c * x2 + p.k * y[k] + float(p.Psi(y[k]))) / p.g_u
        u = min(max(w, p.u_min), p.u_max)
        sat = 1.0 if w > p.u_max else (-1.0 if w < p.u_min else 0.0)
        out.append(u)
    return np.array(out)


@pytest.mark.parametrize("phi_factor", [1.0, 0.0])
def test_smc_kernel_matches_an_independent_implementation(smc_gains, phi_factor):
    g = smc_gains.replace(phi=smc_gains.phi * phi_factor)
    rng = np.random.default_rng(1)
    n = 300
    t = np.arange(n) / g.fs
    ref = ps.sine_reference(50.0)
    r, rd, rdd = ref.evaluate(t)
    y = r + rng.normal(0, 50e-9, n) - 0.3e-6 * np.exp(-t / 2e-3)
    c = SMC(g)
    u = np.array([c.step(y[k], r[k], rd[k], rdd[k]) for k in range(n)])
    np.testing.assert_allclose(u, _smc_reference(g, y, r, rd, rdd), rtol=1e-9, atol=1e-9)
    assert c.monitor("s") != 0.0


def test_smc_pi_with_the_identity_inverse_is_smc(smc_gains):
    ident = SMCPIGains(smc=smc_gains, pi_p0=1.0, pi_weights=(0.0, 0.0), pi_thresholds=(0.0, 0.1), pi_offset=0.0)
    a, b = SMC(smc_gains), SMCPI(ident)
    ref = ps.multi_reference()
    r, rd, rdd = ref.evaluate(np.arange(200) / FS)
    y = r - 1e-7
    ua = [a.step(y[k], r[k], rd[k], rdd[k]) for k in range(200)]
    ub = [b.step(y[k], r[k], rd[k], rdd[k]) for k in range(200)]
    assert ua == ub


def test_direct_inverse_identification(twin, smc_pi_gains):
    g = smc_pi_gains
    assert g.n_operators == 10 and g.span == (10e-6, 40e-6)
    th = np.array(g.pi_thresholds)
    assert th[0] == 0.0 and np.allclose(np.diff(th), th[1])  # r_i = i dw/(2n)
    # the record spans the operating interval and the inverse reproduces its voltage
    u, y, dt = pi_record(twin, fs=FS, span=(10e-6, 40e-6))
    tail = y[-int(1 / dt):]
    assert tail.min() == pytest.approx(10e-6, abs=1.5e-6) and tail.max() == pytest.approx(40e-6, abs=1.5e-6)
    p = twin.nominal_params("x")
    w = (p.k * y + p.Psi(y)) / p.g_u
    u_hat = g.inverse_operator().simulate(w) + g.pi_offset
    sl = slice(len(u) // 3, None)
    rel = np.sqrt(np.mean((u_hat[sl] - u[sl]) ** 2)) / np.ptp(u[sl])
    lin = np.polyfit(w[sl], u[sl], 1)
    rel_lin = np.sqrt(np.mean((np.polyval(lin, w[sl]) - u[sl]) ** 2)) / np.ptp(u[sl])
    assert rel < 0.02 and rel < 0.5 * rel_lin      # the PI inverse halves the error of a linear inverse
    # a given record gives the same design as the generated one
    g2 = design_smc_pi(twin, fs=FS, record=(u, y, dt))
    assert g2.pi_weights == pytest.approx(g.pi_weights) and g2.pi_p0 == pytest.approx(g.pi_p0)
    # the rule design below the simulator fits the record it is given, and only that
    assert baselines.design_smc_pi(twin, fs=FS, record=(u, y, dt)).to_dict() == g2.to_dict()
    with pytest.raises(ParameterError, match="record must be the open-loop record"):
        baselines.design_smc_pi(twin, fs=FS)


def test_model_kinds_and_refusals(twin):
    p = twin.nominal_params("x")
    ident = types.SimpleNamespace(params=p, dead_time=70e-6, noise_rms=2e-9, dynamics="full")
    for m in (p, twin, ident):
        assert design_smc(m, fs=FS).K == pytest.approx(320.0)
        assert design_pid(m, fs=FS).ki > 0
    quasi = types.SimpleNamespace(params=p, dead_time=0.0, noise_rms=0.0, dynamics="quasi-static")
    for fn in (design_smc, design_pid, design_smc_pi):
        with pytest.raises(DesignError, match="quasi-static"):
            fn(quasi, fs=FS)
    with pytest.raises(ParameterError, match="model must be"):
        design_smc(object(), fs=FS)
    with pytest.raises(DesignError, match="no hysteresis"):
        design_smc(p.replace(beta0=0.0), fs=FS)
    with pytest.raises(ParameterError, match="span"):
        design_smc_pi(twin, fs=FS, span=(40e-6, 10e-6))
    with pytest.raises(ParameterError, match="record"):
        design_smc_pi(twin, fs=FS, record=(np.zeros(5), np.zeros(5), 1e-4))


# -- B1: margins, independently --------------------------------------------------------------------
def _loop_independent(g: ps.PIDGains, stiffness, realism):
    """the B1 loop built from scratch with python-control transfer functions"""
    p = ps.digital_twin().nominal_params("x")
    Ts = 1.0 / g.fs
    s = ct.tf("s")
    wa, wse = 2 * np.pi * realism.amp_bandwidth, 2 * np.pi * realism.sensor_bandwidth
    w2, z2, k2 = 2 * np.pi * realism.mode2_freq, realism.mode2_zeta, realism.mode2_kappa
    P = p.g_u * (1 / (p.m * s**2 + p.c * s + stiffness) + k2 / p.k * w2**2 / (s**2 + 2 * z2 * w2 * s + w2**2))
    P = P / (1 + s / wa) / (1 + s / wse)
    Pd = ct.c2d(ct.ss(P), Ts, "zoh")
    wf = 2 * math.pi * g.derivative_cutoff
    C = ct.tf([g.kp], [1.0], Ts) + ct.tf([g.ki * Ts, 0.0], [1.0, -1.0], Ts)
    if g.kd:
        C = C + ct.tf([g.kd * wf, -g.kd * wf], [1 + wf * Ts, -1.0], Ts)
    return ct.ss(C) * Pd * ct.ss(ct.tf([1.0], [1.0, 0.0], Ts))   # one-sample computation delay


def _independent_margins(L, fs):
    gm, pm, _, _, wgc, _ = ct.stability_margins(L, method="frd")
    w = np.geomspace(1.0, np.pi * fs * 0.9999, 30_000)
    resp = L(np.exp(1j * w / fs))
    ms = float(np.max(1 / np.abs(1 + np.asarray(resp).ravel())))
    stable = np.max(np.abs(ct.feedback(L, 1).poles())) < 1
    return 20 * np.log10(gm), pm, ms, wgc / (2 * np.pi), stable


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_pid_margins_independently(pid_gains, twin):
    g = pid_gains
    assert g.kp == 0.0 and g.kd == 0.0 and g.feedforward == twin.nominal_params("x")
    assert 1.2e7 < g.ki < 3e7                       # METHOD §5: about 2e7 V/(m s)
    p = twin.nominal_params("x")
    ks = (p.k, p.k + p.beta0 * p.sigma0, p.k + 2 * p.beta0 * p.sigma0)
    binding = []
    for kk, mine in zip(ks, pid_margins(g, twin)):
        gm, pm, ms, fc, stable = _independent_margins(_loop_independent(g, kk, twin.realism), g.fs)
        assert stable and mine["stable"]
        assert gm >= 6.0 - 0.05 and pm >= 45.0 and ms <= 2.0 + 0.01
        assert mine["gm_db"] == pytest.approx(gm, abs=0.1) and mine["ms"] == pytest.approx(ms, rel=0.01)
        binding.append(min(gm - 6.0, 2.0 - ms))
    assert min(binding) < 0.05                      # K_I is maximal: a constraint is active
    # 20 % more K_I breaks a constraint at some stiffness
    g2 = ps.PIDGains(fs=g.fs, ki=1.2 * g.ki, feedforward=g.feedforward)
    worst = [_independent_margins(_loop_independent(g2, kk, twin.realism), g.fs) for kk in ks]
    assert min(w[0] for w in worst) < 6.0 or max(w[2] for w in worst) > 2.0
    # at the small-signal stiffness: crossover about 30 Hz, gain margin 7-11 dB (METHOD: 34 Hz, 9 dB)
    gm, _, _, fc, _ = _independent_margins(_loop_independent(g, ks[1], twin.realism), g.fs)
    assert 20 < fc < 45 and 7 < gm < 11


def test_pid_crossover_and_search(twin):
    g = design_pid(twin, fs=FS, crossover=25.0, **AS_WRITTEN)
    fc = [m["crossover_hz"] for m in pid_margins(g, twin)]
    assert fc[1] == pytest.approx(25.0, rel=0.02)
    with pytest.raises(DesignError, match="unstable"):
        design_pid(twin, fs=FS, crossover=200.0, **AS_WRITTEN)
    # the notch lifts the resonance: 200 Hz is reachable with it
    gn = design_pid(twin, fs=FS, crossover=200.0)
    assert pid_margins(gn, twin)[1]["crossover_hz"] == pytest.approx(200.0, rel=0.02)
    g3 = design_pid(twin, fs=FS, kd=None, notch=False)   # derivative searched too: more K_I, constraints held
    assert g3.ki >= design_pid(twin, fs=FS, **AS_WRITTEN).ki
    for m in pid_margins(g3, twin):
        assert m["stable"] and m["gm_db"] >= 5.9 and m["ms"] <= 2.02


def test_strong_b1_notch_and_derivative(twin, pid_gains):
    # the default B1: K_D searched and an ideal notch at the design model's small-signal resonance
    g = design_pid(twin, fs=FS)
    p = twin.nominal_params("x")
    f_ss = np.sqrt((p.k + p.beta0 * p.sigma0) / p.m) / (2 * np.pi)
    assert g.notch_freq == pytest.approx(f_ss) and g.notch_zeta == 0.0 and g.notch_q == pytest.approx(1.0)
    assert g.kd > 0 and g.ki > 5 * pid_gains.ki
    for m in pid_margins(g, twin):      # the constraints hold with the notch in the loop (C N P)
        assert m["stable"] and m["gm_db"] >= 5.9 and m["ms"] <= 2.02
    # without the notch the same gains are unstable: the notch is what buys the gain
    bare = ps.PIDGains(fs=g.fs, kp=g.kp, ki=g.ki, kd=g.kd, feedforward=g.feedforward)
    assert not all(m["stable"] for m in pid_margins(bare, twin))
    # on the full twin (true plant off the model) it tracks the multi-frequency reference 5x better
    ref, dur, t0 = REFS["multi"]
    strong = _metrics(ps.simulate(twin, controller=ps.PID(g), reference=ref, duration=dur, seed=3), t0)
    plain = _metrics(ps.simulate(twin, controller=ps.PID(pid_gains), reference=ref, duration=dur, seed=3), t0)
    assert strong[0] < 3.0 and strong[0] < plain[0] / 5, (strong, plain)
    with pytest.raises(DesignError, match="Nyquist"):
        design_pid(twin, fs=FS, notch=15e3)


# -- closed loops on the full-realism twin ---------------------------------------------------------
def _metrics(res, t0):
    w = res.window(t0)
    e, r = res.error[w, 0], res.r[w, 0]
    rng = np.ptp(r)
    return 1e3 * np.sqrt(np.mean(e**2)) / rng, 1e3 * np.max(np.abs(e)) / rng


# METHOD §6.6 prototype e_rms [per mille]: indicative, so the test accepts a factor 2 either way
PROTOTYPE = {("pid", "sin10"): 21.7, ("pid", "multi"): 27.2, ("smc", "sin10"): 16.2, ("smc", "multi"): 22.5,
             ("smc-pi", "sin10"): 4.00, ("smc-pi", "multi"): 4.75}
REFS = {"sin10": (ps.sine_reference(10.0), 0.3, 0.2), "multi": (ps.multi_reference(), 0.75, 0.25)}


@pytest.mark.parametrize("which", ["pid", "smc", "smc-pi"])
@pytest.mark.parametrize("ref", ["sin10", "multi"])
def test_closed_loop_on_the_full_twin(which, ref, twin, pid_gains, smc_gains, smc_pi_gains):
    c = {"pid": ps.PID(pid_gains), "smc": SMC(smc_gains), "smc-pi": SMCPI(smc_pi_gains)}[which]
    sig, dur, t0 = REFS[ref]
    res = ps.simulate(twin, controller=c, reference=sig, duration=dur, fs=FS, seed=3)
    e_rms, e_max = _metrics(res, t0)
    proto = PROTOTYPE[(which, ref)]
    assert 0.5 * proto < e_rms < 2.0 * proto, f"{which} {ref}: e_rms {e_rms:.3g} per mille vs prototype {proto}"
    assert e_max < 4 * e_rms
    u = res.u[res.window(t0), 0]
    assert u.min() > 0.0 and u.max() < 7.5           # no saturation after the start


def test_sign_variant_chatters(twin, smc_gains):
    sig, dur, t0 = REFS["sin10"]
    smooth = ps.simulate(twin, controller=SMC(smc_gains), reference=sig, duration=dur, fs=FS)
    sign = ps.simulate(twin, controller=SMC(smc_gains.replace(phi=0.0)), reference=sig, duration=dur, fs=FS)
    w = sign.window(t0)
    assert _metrics(sign, t0)[0] > 5 * _metrics(smooth, t0)[0]   # METHOD: about 275 per mille
    assert np.std(np.diff(sign.u[w, 0])) > 20 * np.std(np.diff(smooth.u[w, 0]))


def test_stacked_frequency_response_is_python_controls_bit_for_bit(twin):
    """the design grid evaluates the sampled plant at every point in one stacked solve: the numbers of
    python-control's own per-point evaluation (``StateSpace.__call__``), bit for bit"""
    dp = design_plant(twin, fs=FS)
    grid = baselines._LoopGrid(dp, FS, n=1500)
    for kk, P in zip(baselines._stiffnesses(dp.params), grid.P):
        G = baselines.plant_discrete(dp, FS, kk)
        assert G.nstates > 1
        assert P.tobytes() == np.asarray(G(grid.z)).reshape(-1).tobytes()
    one = ct.ss(ct.tf([1.0], [1.0, -0.5], 1.0 / FS))  # python-control's closed form for one state
    z = grid.z[:50]
    assert baselines._frequency_response(one, z).tobytes() == np.asarray(one(z)).reshape(-1).tobytes()
