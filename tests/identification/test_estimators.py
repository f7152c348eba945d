"""Estimators: recovery of the identifiable invariants from noise-free simulated data, prediction of a
fresh input with noise, real records (shortened), conventions (fit returns self, predict = free run)."""


import numpy as np
import pytest

import piezostage as ps
from piezostage.identification import (BoucWenEstimator, HFMEstimator, IdentifiedModel, LinearEstimator,
                                       PrandtlIshlinskiiEstimator, estimator, load_model)
from piezostage.identification import evaluate_model
from piezostage.models.hysteresis import BoucWenOscillatorParams, simulate_oscillator
from piezostage.signals import multisine

FS_TWIN = 10_000.0
FAST = dict(n_global=8, n_starts=2, max_nfev=120, max_dead_time=2e-4)


def _twin(excitation, duration, noise=0.0, seed=0):
    st = ps.digital_twin(ideal=True, noise_rms=noise)
    res = ps.simulate(st, excitation=excitation, duration=duration, fs=FS_TWIN, seed=seed)
    return st, res.u[:, 0].copy(), res.y[:, 0].copy()


@pytest.fixture(scope="module")
def twin_fit():
    st, u, y = _twin(ps.paper_multi(), 0.25)
    return st, HFMEstimator(dynamics="full", **FAST).fit(u, y, dt=1 / FS_TWIN)


def test_hfm_recovers_invariants_noise_free(twin_fit):
    st, est = twin_fit
    true = st.true_params("x").invariants()
    got = est.model_.invariants()
    assert set(got) == set(true)
    for k, v in true.items():
        assert got[k] == pytest.approx(v, rel=0.01), k
    p = est.params_
    assert isinstance(p, ps.StageParams)
    assert (p.sigma0, p.psi[0], p.k_am, p.beta2, p.m) == (1.0, 0.0, 20.0, 0.0, 0.15)
    assert est.dead_time_ == 0.0 and abs(est.offset_) < 1e-12
    assert est.model_.dynamics == "full"
    assert "m = 0.15 kg fixed" in est.model_.provenance["fixed"]["statement"]


def test_hfm_with_2nm_noise_predicts_fresh_input():
    noise = 2e-9
    st, u, y = _twin(ps.paper_multi(), 0.25, noise=noise, seed=1)
    est = HFMEstimator(dynamics="full", **FAST).fit(u, y, dt=1 / FS_TWIN)
    _, uv, yv = _twin(ps.paper_sine(), 0.2, noise=noise, seed=7)  # fresh input, fresh noise
    err = est.predict(uv, dt=1 / FS_TWIN) - yv
    rmse = float(np.sqrt(np.mean(err ** 2)))
    assert rmse <= 3 * noise, rmse
    assert est.noise_rms_ == pytest.approx(noise, rel=0.3)
    assert est.score(uv, yv) > 99.9


def _bw_data(seed, n_per=1024, periods=3, noise=0.0):
    fs = 750.0
    sig = multisine(f_min=5.0, f_max=150.0, rms=50.0, period=n_per / fs, seed=seed)
    u = np.tile(sig(np.arange(n_per) / fs), periods + 6)
    y = simulate_oscillator(BoucWenOscillatorParams(), u, fs, periodic=True)
    u, y = u[6 * n_per:], y[6 * n_per:]  # periodic steady state (6 periods = 20 decay times dropped)
    return u, y + noise * np.random.default_rng(seed).standard_normal(u.size), fs


@pytest.fixture(scope="module")
def bw_fit():
    u, y, fs = _bw_data(1)
    return BoucWenEstimator(input_unit="N", n_global=8, n_starts=2, max_nfev=120, max_dead_time=0.0).fit(u, y, dt=1 / fs)


def test_bouc_wen_recovers_invariants_noise_free(bw_fit):
    p = bw_fit.params_
    t = BoucWenOscillatorParams()
    for name in ("m_L", "c_L", "k_L", "alpha"):
        assert getattr(p, name) == pytest.approx(getattr(t, name), rel=0.01), name
    assert p.beta == 1.0 and bw_fit.model_.input_gain == 1.0
    assert p.gamma == pytest.approx(t.beta * t.gamma, rel=0.01)
    assert p.delta == pytest.approx(t.beta * t.delta, rel=0.01)
    assert bw_fit.model_.provenance["initial_state"].startswith("periodic")


def test_bouc_wen_with_2nm_noise_predicts_fresh_input():
    noise = 2e-9
    u, y, fs = _bw_data(2, noise=noise)
    est = BoucWenEstimator(input_unit="N", n_global=8, n_starts=2, max_nfev=120, max_dead_time=0.0).fit(u, y, dt=1 / fs)
    uv, yv, _ = _bw_data(3, periods=2, noise=noise)
    m, _ = evaluate_model(est.model_, uv, yv, dt=1 / fs)  # periodic steady state, like the data
    assert m["rmse"] <= 3 * noise, m


def test_bouc_wen_benchmark_training_record(shared_data):
    d = np.load(shared_data / "boucwen" / "boucwen_train_forgione.npz")
    u, y, fs = d["u"][:16384], d["y"][:16384], float(d["fs"])  # two of the five periods
    est = BoucWenEstimator(input_unit="N", n_global=4, n_starts=1, max_nfev=60, max_dead_time=0.0).fit(u, y, dt=1 / fs)
    m = est.metrics_["estimation"]
    assert m["rmse"] < 8e-6  # the record's noise is 7.4e-6 m
    assert est.params_.k_L == pytest.approx(5e4, rel=0.02)
    # my own multisine with the benchmark's true parameters, steady state
    sig = multisine(f_min=5.0, f_max=150.0, rms=50.0, period=2048 / fs, seed=11)
    uv = np.tile(sig(np.arange(2048) / fs), 2)
    yv = simulate_oscillator(BoucWenOscillatorParams(), uv, fs, periodic=True)
    yp = est.model_.simulate(uv, periodic=True) - est.model_.offset
    assert np.sqrt(np.mean((yp[2048:] - yv[2048:]) ** 2)) <= 5e-6


def _p885(shared_data, n=2000):
    d = np.load(shared_data / "piezo" / "p885-dbo" / "p885_identification_1Hz.npz")
    return d["u_V"][:n], d["y_um"][:n] * 1e-6, float(d["fs"])


@pytest.mark.parametrize("family", ["linear", "prandtl-ishlinskii", "hfm", "bouc-wen"])
def test_p885_quasi_static(shared_data, family):
    u, y, fs = _p885(shared_data)
    est = estimator(family, n_global=4, n_starts=1, max_nfev=60).fit(u, y, dt=1 / fs)
    assert est.dynamics_ == "quasi-static"
    assert "too slow" in est.model_.provenance["dynamics_reason"] or family == "prandtl-ishlinskii"
    m = est.metrics_["estimation"]
    bound = {"linear": 2.5e-6, "prandtl-ishlinskii": 0.6e-6, "hfm": 0.4e-6, "bouc-wen": 0.6e-6}[family]
    assert m["rmse"] < bound, m
    assert est.model_.provenance["skipped_startup_samples"] > 0  # the recorder's start-up transient
    assert 1 <= est.model_.dead_time_samples <= 10


def test_dynamics_auto_detects_full_for_broadband():
    fs = FS_TWIN
    sig = multisine(f_min=50.0, f_max=2000.0, rms=0.5, period=0.05, offset=3.0, seed=3)
    st = ps.digital_twin(ideal=True)
    res = ps.simulate(st, excitation=sig, duration=0.1, fs=fs)
    est = HFMEstimator(n_global=4, n_starts=1, max_nfev=30, max_dead_time=0.0)
    from piezostage.identification import resolve_dynamics

    assert resolve_dynamics("auto", res.u[:, 0], 1 / fs)[0] == "full"
    assert resolve_dynamics("auto", np.sin(2 * np.pi * np.arange(2000) / 200), 1 / 200)[0] == "quasi-static"
    del est


def test_model_save_load_and_simulate(tmp_path, twin_fit):
    _, est = twin_fit
    path = est.model_.save(tmp_path / "m.json")
    m2 = load_model(path)
    assert isinstance(m2, IdentifiedModel) and m2.params == est.params_
    u = ps.paper_sine().sample(500, 1 / FS_TWIN)[:, 0]
    np.testing.assert_allclose(m2.simulate(u), est.predict(u), rtol=0, atol=1e-15)
    assert m2.state_names == ("x_m", "v_m_per_s", "z_m")
    x0 = m2.simulate(u, x0=[1e-6, 0.0, 0.0])
    assert x0[0] == pytest.approx(1e-6 + m2.offset)


def test_estimator_conventions(twin_fit):
    _, est = twin_fit
    fresh = HFMEstimator(m=0.2)
    assert fresh.get_params()["m"] == 0.2 and not hasattr(fresh, "model_")
    with pytest.raises(ps.IdentificationError, match="not fitted"):
        fresh.predict([0.0, 1.0])
    with pytest.raises(ps.ParameterError, match="rate-independent"):
        PrandtlIshlinskiiEstimator(dynamics="full").fit(np.sin(np.linspace(0, 20, 400)), np.zeros(400), dt=0.01)
    with pytest.raises(ps.ParameterError, match="unknown model family"):
        estimator("nonsense")
    u = np.sin(np.linspace(0, 20, 400))
    assert LinearEstimator(dynamics="quasi-static").fit(u, 2e-6 * u, dt=0.01).score(u, 2e-6 * u) == pytest.approx(100.0)


def test_seeded_fits_are_reproducible(shared_data):
    u, y, fs = _p885(shared_data, 1200)
    a = HFMEstimator(seed=3, n_global=6, n_starts=2, max_nfev=40).fit(u, y, dt=1 / fs).model_.invariants()
    b = HFMEstimator(seed=3, n_global=6, n_starts=2, max_nfev=40).fit(u, y, dt=1 / fs).model_.invariants()
    assert a == b


def _twin_fractional_lag(lag_fine: int, up: int = 5, noise: float = 2e-9, duration: float = 0.25):
    """a record at FS_TWIN whose held input reaches the stage ``lag_fine / up`` samples late: the
    ideal twin simulated ``up`` times faster with ``lag_fine`` samples of delay, the input a
    zero-order hold at FS_TWIN and the output sampled at FS_TWIN"""
    st = ps.digital_twin(ideal=True, noise_rms=noise, delay_samples=lag_fine)
    n = round(duration * FS_TWIN)
    u = ps.paper_multi().sample(n, 1 / FS_TWIN)[:, 0]
    res = ps.simulate(st, excitation=np.repeat(u, up), duration=duration, fs=FS_TWIN * up, seed=5)
    return st, u, res.y[::up, 0].copy()


def test_hfm_recovers_a_fractional_dead_time(tmp_path):
    st, u, y = _twin_fractional_lag(2)  # 0.4 samples
    est = HFMEstimator(dynamics="full", **{**FAST, "max_dead_time": 5e-4}).fit(u, y, dt=1 / FS_TWIN)
    assert est.model_.dead_time_samples == pytest.approx(0.4, abs=0.1)
    assert "continuous" in est.model_.provenance["dead_time_fit"]
    # the lag is not absorbed as damping (rounded to 0 samples it would make c/m about 5x too large;
    # 16/20 Hz with 2 nm noise pins c/m to some 20 % only)
    assert est.model_.invariants()["c/m"] == pytest.approx(st.true_params("x").invariants()["c/m"], rel=0.3)
    # predict applies the same fractional delay as the fit; JSON keeps it
    np.testing.assert_allclose(est.predict(u), est.y_fit_, rtol=0, atol=1e-15)
    m2 = load_model(est.model_.save(tmp_path / "frac.json"))
    assert m2.dead_time == est.dead_time_
    np.testing.assert_allclose(m2.simulate(u), est.predict(u), rtol=0, atol=1e-15)


def test_fractional_zoh_delay_is_exact_and_continuous():
    from piezostage.identification._simulate import simulate_full, stage_row as _stage_row

    row = _stage_row(ps.StageParams())
    u = ps.paper_multi().sample(400, 1 / FS_TWIN)[:, 0] + 0.3 * np.sin(np.arange(400))  # broadband steps
    dt = 1 / FS_TWIN
    # 0.3 samples with 10 substeps == the hold delayed by 3 steps on a 10x finer grid
    fine = np.concatenate((np.full(3, u[0]), np.repeat(u, 10)[:-3]))
    ref = simulate_full(row, fine, dt / 10, 1)[::10]
    got = simulate_full(row, u, dt, 10, frac=0.3)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.ptp(ref))
    # a split RK4 step: continuous in the fraction, and frac -> 1 meets the next whole sample
    a, b = simulate_full(row, u, dt, 10, frac=0.3449999), simulate_full(row, u, dt, 10, frac=0.345)
    assert np.max(np.abs(a - b)) < 1e-6 * np.ptp(a)
    u1 = np.concatenate(([u[0]], u[:-1]))
    np.testing.assert_allclose(simulate_full(row, u, dt, 10, frac=1 - 1e-12), simulate_full(row, u1, dt, 10),
                               rtol=0, atol=1e-9 * np.ptp(a))


def test_bouc_wen_recovers_a_fractional_dead_time():
    fs, n_per = 750.0, 1024
    sig = multisine(f_min=5.0, f_max=150.0, rms=50.0, period=n_per / fs, seed=1)
    t = np.arange(n_per * 9) / fs
    y = simulate_oscillator(BoucWenOscillatorParams(), sig(t - 0.4 / fs), fs, periodic=True)[6 * n_per:]
    u = sig(t)[6 * n_per:]
    est = BoucWenEstimator(input_unit="N", n_global=8, n_starts=2, max_nfev=120, max_dead_time=2 / fs).fit(u, y, dt=1 / fs)
    assert est.model_.dead_time_samples == pytest.approx(0.4, abs=0.02)
    assert est.params_.k_L == pytest.approx(BoucWenOscillatorParams().k_L, rel=0.01)
    yp = est.model_.simulate(u, periodic=True)  # from rest: compare the last period
    np.testing.assert_allclose(yp[-n_per:], est.y_fit_[-n_per:], rtol=0, atol=1e-9 * np.ptp(y))
