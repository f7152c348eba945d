"""AISMC (METHOD §2-§4): conformance kit, the per-sample algorithm's properties, the analytic error
estimate (E1)/(E2), the design rules and refusals, and the closed-loop acceptance on the twin."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.aismc import AISMC, AISMCGains
from piezostage.controllers.design import ROBUST_PO_FACTOR, error_gain
from piezostage.errors import DesignError, ParameterError
from piezostage.observers import hgo_noise_rms

from piezostage.testing import check_controller
from piezostage.tuning import design_aismc

FS = 20000.0
TWIN = ps.digital_twin()
NOMINAL = TWIN.nominal_params("x")


def per_mille(res, window):
    n = int(round(window * res.fs))
    e = res.x[-n:, 0] - res.r[-n:, 0]
    rng = np.ptp(res.r[-n:, 0])
    return 1000 * np.sqrt(np.mean(e**2)) / rng, 1000 * np.max(np.abs(e)) / rng


@pytest.fixture(scope="module")
def rule_gains():
    return design_aismc(NOMINAL, fs=FS, auto=False)


@pytest.fixture(scope="module")
def auto_gains():
    return design_aismc(NOMINAL, fs=FS)


# ---- gains object --------------------------------------------------------------------------------
def test_gains_validation_and_json_roundtrip(rule_gains):
    d = json.loads(json.dumps(rule_gains.to_dict()))
    assert d["kind"] == "aismc" and d["model"]["m"] == NOMINAL.m
    back = AISMCGains.from_dict(d)
    assert back == rule_gains
    g = rule_gains.replace(mode="fixed-time", velocity_observer="levant", adaptive_law="huang", gamma_sigma=5.0)
    assert AISMCGains.from_dict(json.loads(json.dumps(g.to_dict()))) == g
    with pytest.raises(ParameterError, match="unknown"):
        AISMCGains.from_dict({**d, "bogus": 1})
    with pytest.raises(ParameterError, match="mode"):
        rule_gains.replace(mode="pid")
    with pytest.raises(ParameterError, match="zeta"):
        rule_gains.replace(zeta=0.5)
    with pytest.raises(ParameterError, match="p_o"):
        rule_gains.replace(p_o=2.5 * FS)
    with pytest.raises(ParameterError, match="K0"):
        rule_gains.replace(K0=1.0)
    with pytest.raises(ParameterError, match="gains"):
        AISMC(NOMINAL)


def test_rule_design_follows_method_3_8(rule_gains):
    g = rule_gains
    Ts = 1 / FS
    assert g.a * Ts == pytest.approx(0.25)
    # the robust default places the HGO pole ROBUST_PO_FACTOR x the METHOD rule's (as written: 2 kHz)
    assert g.p_o == pytest.approx(ROBUST_PO_FACTOR * 2 * math.pi * 2000) and g.p_o * Ts <= 0.95
    as_written = design_aismc(NOMINAL, fs=FS, auto=False, variant="as-written")
    assert as_written.p_o == pytest.approx(2 * math.pi * 2000)
    assert g.p_o >= 4 * 2 * math.pi * g.f_n
    lag = ps.Realism().io_lag_s(FS)
    assert 2 * math.pi * g.f_n * lag == pytest.approx(0.35)  # 384 Hz for the 145 us loop lag
    assert g.l0 == pytest.approx(0.5 * NOMINAL.m * g.a**2 / (4 * NOMINAL.beta0))  # 0.234
    assert g.l0 == pytest.approx(0.234, abs=1e-3)
    sig_s = hgo_noise_rms(g.p_o, Ts, math.sqrt(2e-9**2 + (100e-6 / 2**16) ** 2 / 12))
    assert g.mu >= 3 * sig_s * g.a / g.rho
    assert (g.K0, g.K_max, g.gamma, g.rho) == pytest.approx((50.0, 2000.0, 2e5, 0.5), rel=1e-2)
    assert g.z_bound == pytest.approx(1.5 * NOMINAL.z_sat)
    # lag compensation over 70 % of the loop lag; transient layer = loop lag + HGO velocity lag
    assert g.lag_compensation == pytest.approx(0.7 * lag)
    assert g.layer_lag == pytest.approx(lag + 2 / g.p_o)
    # 0 switches both off (METHOD Eq. (7) and §3.5 as written), the AISMCGains defaults
    g0 = design_aismc(NOMINAL, fs=FS, auto=False, lag_compensation=0.0, layer_lag=0.0)
    assert (g0.lag_compensation, g0.layer_lag) == (0.0, 0.0) == (AISMCGains(model=NOMINAL).lag_compensation,
                                                               AISMCGains(model=NOMINAL).layer_lag)


# ---- conformance kit -----------------------------------------------------------------------------
@pytest.mark.parametrize("changes", [
    {},
    {"mode": "fixed-time"},
    {"velocity_observer": "levant"},
    {"adaptive_law": "huang", "gamma_sigma": 10.0, "switching": "tanh"},
    {"hgo_method": "alpha-beta", "notch_freq": 4200.0, "preview_samples": 1.0, "anti_windup": False},
])
def test_conformance_kit(rule_gains, changes):
    g = rule_gains.replace(**changes)
    info = check_controller(lambda: AISMC(g))
    assert info["derived_derivative_error_V"] < 0.01


# ---- per-sample algorithm ----------------------------------------------------------------------
def test_s_starts_at_zero_and_the_integral_is_causal(rule_gains):
    """s(0) = 0 from a 20 um initial error, and I_k - I_{k-1} = T_s v0_{k-1} (causality rule §3.4)"""
    res = ps.simulate(TWIN, controller=AISMC(rule_gains), reference=ps.transient_reference(), duration=0.01, fs=FS)
    s, v0, integral = (res.monitors[k][:, 0] for k in ("s", "v0", "integral"))
    assert s[0] == 0.0
    assert abs(res.monitors["e1"][0, 0]) > 19e-6
    assert integral[0] == 0.0
    unsat = res.monitors["saturated"][:-1, 0] == 0
    assert unsat.all()
    # to the rounding of the running sum (a few ulp of |I|)
    assert np.diff(integral) == pytest.approx(v0[:-1] / FS, rel=1e-12, abs=4 * np.finfo(float).eps * np.abs(integral).max())
    # s = e2 - e2(0) - I with e2 = v_hat - r_dot
    R = ps.transient_reference().sample(res.t.size, 1 / FS)
    e2 = res.monitors["v_hat"][:, 0] - R[:, 1]
    assert s == pytest.approx(e2 - e2[0] - integral, abs=1e-12)


def test_anti_windup_freezes_the_gain_and_feeds_the_deficit(rule_gains):
    """a reference out of reach saturates u: K_hat is frozen and s does not wind up"""
    ref = ps.Constant(120e-6)
    runs = {}
    for aw in (True, False):
        res = ps.simulate(TWIN, controller=AISMC(rule_gains.replace(anti_windup=aw)), reference=ref, duration=0.02, fs=FS)
        runs[aw] = res
    res = runs[True]
    sat = res.monitors["saturated"][:, 0]
    K = res.monitors["K_hat"][:, 0]
    assert np.mean(sat == 1) > 0.9
    held = np.flatnonzero(sat[:-1] != 0) + 1  # samples that follow a saturated one
    assert np.all(K[held] == K[held - 1])
    assert np.abs(res.monitors["s"][:, 0]).max() < 0.1 * np.abs(runs[False].monitors["s"][:, 0]).max()


def test_non_finite_measurement_holds_the_output(rule_gains):
    c = AISMC(rule_gains)
    assert c.step(math.nan, 1e-5) == rule_gains.u_safe
    u = [c.step(1e-5 + 1e-8 * k, 1.2e-5) for k in range(20)]
    s0 = c.state
    assert c.step(math.inf, 1.2e-5) == u[-1]
    assert np.array_equal(c.state, s0)


def test_lag_compensation_evaluates_the_cancellation_at_the_predicted_state(rule_gains):
    """with unsaturated outputs the controller state does not depend on u, so two controllers fed the
    same samples differ exactly by the predicted stiffness and hysteresis terms of Eq. (7)"""
    tp = 1e-4
    plain = AISMC(rule_gains.replace(lag_compensation=0.0, layer_lag=0.0))
    pred = AISMC(rule_gains.replace(lag_compensation=tp, layer_lag=0.0))
    t = np.arange(200) / FS
    y = 20e-6 + 5e-6 * np.sin(2 * math.pi * 50 * t)
    r = 20e-6 + 5e-6 * np.sin(2 * math.pi * 50 * (t - 1e-4))
    m = rule_gains.model

    def psi(x):
        return m.psi[0] * x + m.psi[1] * x**3 + m.psi[2] * x**5

    for k in range(t.size):
        u0 = plain.step(y[k], r[k])
        u1 = pred.step(y[k], r[k])
        st = plain.state
        assert np.array_equal(st[:5], pred.state[:5])  # observers, integral: identical
        v, z0 = plain.monitor("v_hat"), plain.monitor("z0_hat")
        yp = y[k] + tp * v
        dz = tp * (m.sigma0 * v - m.sigma1 * abs(v) * z0)
        expected = (m.k * (yp - y[k]) + psi(yp) - psi(y[k]) + m.beta0 * dz) / m.g_u
        assert 0.0 < u0 < m.u_max and 0.0 < u1 < m.u_max
        assert u1 - u0 == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_transient_layer_keeps_the_robust_part_linear_at_the_start():
    """from rest with a 20 um error the lag of the nominal acceleration drives s far outside the
    METHOD layer K_hat/a; the transient layer raises the saturation level to K_hat + a tau_v |v0|
    (with the METHOD observer pole, 2 kHz: the robust default's faster HGO lags less)"""
    rule_gains = design_aismc(NOMINAL, fs=FS, auto=False, p_o=2 * math.pi * 2000)
    ref = ps.transient_reference()
    runs = {}
    for tv in (0.0, rule_gains.layer_lag):
        g = rule_gains.replace(layer_lag=tv)
        res = ps.simulate(TWIN, controller=AISMC(g), reference=ref, duration=0.01, fs=FS)
        runs[tv] = res
        s, K, v0, v1 = (res.monitors[k][:, 0] for k in ("s", "K_hat", "v0", "v1"))
        level = np.minimum(K + g.a * tv * np.abs(v0), g.K_max)
        assert np.all(np.abs(v1) <= level * (1 + 1e-12))
        inside = np.abs(s) * g.a < level
        assert v1[inside] == pytest.approx(-g.a * s[inside], rel=1e-9)
    def saturated_samples(tv):
        K, v0, s = (runs[tv].monitors[k][:, 0] for k in ("K_hat", "v0", "s"))
        return int(np.sum(np.abs(s) * rule_gains.a > K + rule_gains.a * tv * np.abs(v0)))

    assert saturated_samples(0.0) >= 20  # METHOD layer: the robust part saturates for 1.6 ms (32 samples)
    assert saturated_samples(rule_gains.layer_lag) <= 2  # transient layer: linear but for 1 sample


# ---- analytic error estimate (E1)/(E2) ---------------------------------------------------------
@pytest.mark.parametrize("f", [20.0, 80.0])
@pytest.mark.parametrize("with_observer", [True, False])
def test_analytic_error_estimate_against_simulation(rule_gains, f, with_observer):
    """a matched sinusoidal disturbance Delta on the ideal plant: |e1| = |E(j w)| Delta (METHOD §3.7)"""
    # the analysis is of the loop without the online stiffness estimate (k_adapt = 0)
    g = rule_gains.replace(K0=2000.0, K_max=2000.0, gamma=0.0, k_adapt=0.0, **({} if with_observer else {"l0": 0.0, "l1": 0.0}))
    stage = TWIN.ideal()
    T, Delta = 0.3, 50.0
    n = int(T * FS)
    t = np.arange(n) / FS
    force = NOMINAL.m * Delta * np.sin(2 * math.pi * f * (t + 0.5 / FS))  # mid-sample of the ZOH interval
    res = ps.simulate(stage, controller=AISMC(g), reference=ps.Constant(20e-6), duration=T, fs=FS,
                      external_force=force[:, None])
    w = t >= 0.1
    e = res.x[w, 0] - 20e-6
    X = np.column_stack([np.sin(2 * math.pi * f * t[w]), np.cos(2 * math.pi * f * t[w]), np.ones(w.sum())])
    coef, *_ = np.linalg.lstsq(X, e, rcond=None)
    amp = math.hypot(coef[0], coef[1])
    pred = error_gain(g, f) * Delta
    assert amp == pytest.approx(pred, rel=0.05)  # measured: within 1.5 %
    # the linear regime of the analysis holds: s stays inside the boundary layer
    assert np.abs(res.monitors["s"][w, 0]).max() < g.K0 / g.a


# ---- design --------------------------------------------------------------------------------------
def test_design_refuses_forced_options_that_break_the_rules():
    with pytest.raises(DesignError, match=r"p_o\*T_s = 1.26.*by 25.7 %"):
        design_aismc(NOMINAL, fs=10000.0, p_o=2 * math.pi * 2000)
    with pytest.raises(DesignError, match=r"a\*T_s = 0.5 "):
        design_aismc(NOMINAL, fs=FS, a=10000.0)
    with pytest.raises(DesignError, match="unstable"):
        design_aismc(NOMINAL, fs=FS, bandwidth=900.0)
    # the same options are accepted without the simulation check when auto=False
    assert design_aismc(NOMINAL, fs=FS, bandwidth=900.0, auto=False).f_n == 900.0


def test_design_refuses_a_rate_too_low_for_the_resonance():
    """at 5 kHz the loop lag (369 us, 2.2 rad at the 964 Hz resonance) leaves no stable bandwidth on the
    design model: an error that says why, not a design that saturates (it did: 1051 per mille)"""
    with pytest.raises(DesignError, match=r"no stable AISMC design at fs = 5000 Hz.*369 us.*2.23 rad.*963.7 Hz"):
        design_aismc(TWIN, fs=5000.0)


@pytest.mark.parametrize("fs", [10000.0, 50000.0])
def test_default_design_is_valid_at_any_rate(fs):
    g = design_aismc(NOMINAL, fs=fs)
    Ts = 1 / fs
    assert g.a * Ts <= 0.3 and g.p_o * Ts <= 1
    assert 0 < g.l0 <= NOMINAL.m * g.a**2 / (4 * NOMINAL.beta0) + 1e-12  # rule 1 with rho_l <= 1
    res = ps.simulate(TWIN, controller=AISMC(g), reference=ps.multi_reference(), duration=0.4, fs=fs)
    e_rms, _ = per_mille(res, 0.25)
    assert e_rms < 4.0
    assert np.all(res.monitors["saturated"] == 0)


def test_design_from_stage_and_identified_model():
    g_stage = design_aismc(TWIN, fs=FS, auto=False)
    assert g_stage.model == NOMINAL and g_stage.f_n == pytest.approx(384, rel=0.01)
    ident = SimpleNamespace(params=NOMINAL, dead_time=70e-6, noise_rms=2e-9)
    g_id = design_aismc(ident, fs=FS, auto=False)
    lag = 70e-6 + 1.5 / FS
    assert 2 * math.pi * g_id.f_n * lag == pytest.approx(0.35)
    with pytest.raises(ParameterError, match="model"):
        design_aismc(object(), fs=FS)


# ---- acceptance on the full-realism twin (METHOD §6.6, §6.7) -------------------------------------
def test_acceptance_on_the_twin(auto_gains, capsys):
    g = auto_gains
    out = {}
    for name, ref, dur, win in (("sin10", ps.sine_reference(10), 0.3, 0.1), ("sin50", ps.sine_reference(50), 0.2, 0.1),
                                ("multi", ps.multi_reference(), 0.75, 0.5)):
        res = ps.simulate(TWIN, controller=AISMC(g), reference=ref, duration=dur, fs=FS)
        e_rms, e_max = per_mille(res, win)
        out[name] = (e_rms, e_max, float(res.monitors["K_hat"][-1, 0]))
        assert np.all(res.monitors["saturated"] == 0), f"{name}: saturated"
        assert res.monitors["K_hat"][:, 0].max() < 0.1 * g.K_max, f"{name}: K_hat not well below K_max"
    with capsys.disabled():
        print(f"\nAISMC on the twin at 20 kHz (f_n = {g.f_n:.1f} Hz, a = {g.a:g}, l0 = {g.l0:.3f}): "
              + ", ".join(f"{k} e_rms/e_max = {v[0]:.3f}/{v[1]:.3f} per mille, K_hat = {v[2]:.1f}" for k, v in out.items()))
    assert out["sin10"][0] <= 2.0
    assert out["multi"][0] <= 1.5
    assert out["sin50"][0] <= 8.0


def _transient(gains, stage, duration=0.04):
    res = ps.simulate(stage, controller=AISMC(gains), reference=ps.transient_reference(), duration=duration, fs=gains.fs)
    e = np.abs(res.x[:, 0] - res.r[:, 0])
    bad = np.flatnonzero(e >= 100e-9)
    return res, e, (bad[-1] + 1) / gains.fs


@pytest.mark.parametrize("mode", ["lqr", "fixed-time"])
def test_finite_time_transient(auto_gains, mode, capsys):
    """METHOD §6.1: stage at rest at 0, x_d = 20 um + 10 um sin(2 pi 10 t); |e| at 1, 2, 3, 5 ms and the
    settling time to 100 nm, on the full twin (T_f = 2 ms, tau_min = 0.5 ms in the fixed-time mode).

    Thresholds: settling <= 6 ms in both modes (measured 4.45 / 4.35 ms; the prototype of METHOD
    §6.6 settled in 4.6 ms), no ringing left after 10 ms. The design before the fix (Eq. (7) and
    §3.5 as written, auto-design f_n = 328 Hz) settled in 14.2 / 13.8 ms, ringing in a lightly
    damped pair near 250 Hz from the lagged stiffness cancellation; the gains used here without the
    two lag terms do not settle within 40 ms (their bandwidth needs the lag compensation)."""
    g = auto_gains.replace(mode=mode, T_f=2e-3, tau_min=5e-4)
    res, e, settle = _transient(g, TWIN)
    at = {ms: e[int(round(ms * 1e-3 * FS))] for ms in (1, 2, 3, 5)}
    # the ideal plant (no I/O chain), with the design for it (in that mode: the fixed-time mode keeps the
    # METHOD observer pole): the finite-time property is visible
    gi = design_aismc(TWIN.ideal(), fs=FS, mode=mode, T_f=2e-3, tau_min=5e-4)
    _, ei, settle_i = _transient(gi, TWIN.ideal())
    _, _, settle_old = _transient(g.replace(lag_compensation=0.0, layer_lag=0.0), TWIN)
    with capsys.disabled():
        print(f"\ntransient {mode}: |e| at 1/2/3/5 ms = " + "/".join(f"{v * 1e9:.0f}" for v in at.values())
              + f" nm, settling to 100 nm {settle * 1e3:.2f} ms (without lag compensation and transient layer "
              f"{settle_old * 1e3:.2f} ms; ideal plant: |e(2 ms)| = {ei[40] * 1e9:.0f} nm, settling {settle_i * 1e3:.2f} ms), "
              f"max u {res.u.max():.2f} V, effort sum|du| {np.abs(np.diff(res.u[:, 0])).sum():.2f} V")
    assert e[0] == pytest.approx(20e-6, rel=0.01)
    assert settle <= 6e-3
    assert at[5] < 100e-9
    assert e[int(0.01 * FS):].max() < 40e-9
    assert settle_old > 2 * settle  # the cause: the same design without the two lag terms rings
    assert np.all(res.monitors["saturated"] == 0)
    assert res.monitors["K_hat"][:, 0].max() < 0.1 * g.K_max
    if mode == "fixed-time":
        # the terminal constraint: at T_f the ideal-plant error is a small fraction of the start
        assert ei[int(round(g.T_f * FS))] < 0.01 * ei[0]
        assert settle_i <= g.T_f + 0.5e-3


def test_stiffness_margin_in_the_design_summary_matches_the_simulated_breakdown(auto_gains):
    """Eq. (7) cancels the model's stiffness: a true k lower by the fraction (f_n/f_1)^2 nulls the nominal
    loop's position gain w_n^2. The design summary states that margin; on the twin (no other
    mismatch) tracking is fine at half of it and breaks down at it (measured: 0.90 / 46 per mille)."""
    from piezostage._cli.design import summary_rows

    g = auto_gains
    margin = (g.f_n / (math.sqrt(NOMINAL.k / NOMINAL.m) / (2 * math.pi))) ** 2
    row = [v for n, v, u in summary_rows(g) if n.startswith("stiffness overestimate")]
    assert row and float(row[0]) == pytest.approx(100 * margin, rel=1e-3)

    def multi(k_factor, gains):
        p = NOMINAL.replace(k=NOMINAL.k * k_factor)
        stage = ps.digital_twin(mismatch=None).replace(x=p, y=p, z=p)
        res = ps.simulate(stage, controller=AISMC(gains), reference=ps.multi_reference(), duration=0.75, fs=FS)
        return per_mille(res, 0.25)[0]

    plain = g.replace(k_adapt=0.0)  # Eq. (7) with the model's k only (METHOD as written)
    assert multi(1 - 0.5 * margin, plain) < 1.0
    broken = multi(1 - 1.5 * margin, plain)
    assert broken > 10.0
    # the default design's online stiffness estimate keeps the loop where the fixed cancellation breaks
    assert g.k_adapt > 0 and multi(1 - 1.5 * margin, g) < 0.25 * broken


def test_mode_has_one_spelling_and_reads_the_old_one(rule_gains, tmp_path):
    """fixed-time is the one spelling that is stored and printed; fixed_time (files written before the
    rename, old scripts) is read as it; anything else is refused naming the modes"""
    assert ps.controllers.aismc.MODES == ("lqr", "fixed-time")
    old = rule_gains.replace(mode="fixed_time")
    assert old.mode == "fixed-time" and old == rule_gains.replace(mode="fixed-time")
    assert design_aismc(NOMINAL, fs=FS, mode="fixed_time", auto=False).mode == "fixed-time"
    path = ps.save_controller(old, tmp_path / "c.json")
    d = json.loads(path.read_text())
    assert d["gains"]["mode"] == "fixed-time"
    d["gains"]["mode"] = "fixed_time"  # a file written before the rename
    (tmp_path / "old.json").write_text(json.dumps(d))
    assert ps.load_controller(tmp_path / "old.json").gains.mode == "fixed-time"
    with pytest.raises(ParameterError, match="mode must be one of lqr, fixed-time; got 'fixed time'"):
        rule_gains.replace(mode="fixed time")
