"""The repetitive stage (controllers.repetitive): the compiled kernel against an independent reference
implementation, step() == the fused loops == the exported C, its validation, and what it is for: the
periodic error falls period after period without growing back."""

from __future__ import annotations

import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.repetitive import (MAX_SAMPLES, RC_PARAMS, RC_STATE, RepetitiveParams, q_filter, repeat,
                                               with_repetitive)
from piezostage.controllers.serialization import load_controller, save_controller
from piezostage.controllers.supervisor import Supervisor
from piezostage.errors import DataError, ParameterError

FS = 20_000.0
#: a short periodic reference: 20 Hz, period 50 ms = 1000 samples
REF = ps.sine_reference(20.0)
PERIOD = 0.05


@pytest.fixture(scope="module")
def aismc(twin):
    return ps.design_aismc(twin, fs=FS, auto=False)


@pytest.fixture(scope="module")
def pid(twin):
    return ps.design_pid(twin, fs=FS, kd=0.0, notch=False)


def reference_stage(params: RepetitiveParams, fs, y, r):
    """the stage's law written out over whole arrays (no ring buffers): r'_k for the samples y, r"""
    n = params.samples(fs)
    q = q_filter(params.cutoff, fs)
    mq = (q.shape[0] - 1) // 2
    L, kr = params.lead, params.gain
    a = 0.0
    if params.sensor_bandwidth is not None:
        d = fs / (2 * math.pi * params.sensor_bandwidth)
        a = d / (1 + d)
    K = y.shape[0]
    rs = np.empty(K)
    c = np.zeros(K)
    v = np.zeros(K)
    prev = np.nan
    for k in range(K):
        if np.isfinite(r[k]):
            prev = r[k] if k == 0 else a * prev + (1 - a) * r[k]
        rs[k] = prev
        c[k] = sum(q[i + mq] * v[k - n + i] for i in range(-mq, mq + 1) if k - n + i >= 0)
        if k >= L:
            e = rs[k] - y[k]
            v[k - L] = c[k - L] + (kr * e if np.isfinite(e) else 0.0)
    return r + c


def test_kernel_matches_the_reference_implementation():
    rng = np.random.default_rng(3)
    for params in (RepetitiveParams(period=0.01, lead=3, cutoff=2000.0),
                   RepetitiveParams(period=0.0105, gain=1.0, lead=0, cutoff=1500.0, sensor_bandwidth=10e3)):
        K = 7 * params.samples(FS)
        t = np.arange(K) / FS
        r = 20e-6 + 5e-6 * np.sin(2 * np.pi * t / params.period)
        y = r + 1e-7 * np.sin(2 * np.pi * 3 * t / params.period) + 2e-9 * rng.standard_normal(K)
        y[[50, 400, 401]] = np.nan  # lost samples: no learning from them
        r[700] = np.nan
        g, m = params.pack(FS), params.state0(FS)
        out = np.array([repeat(g, m, y[k], r[k], np.nan, np.nan) for k in range(K)])
        ref = reference_stage(params, FS, y, r)
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-18)
        assert np.isnan(out[700]) and np.all(np.isfinite(np.delete(out, 700)))
        # it did learn: the correction after a few periods is of the size of the error it removes
        assert 2e-8 < np.max(np.abs(out - r)[-params.samples(FS):]) < 1e-6


def test_q_filter_is_zero_phase_and_bounded():
    q = q_filter(500.0, FS)
    np.testing.assert_array_equal(q, q[::-1])
    w = np.linspace(0, np.pi, 4000)
    i = np.arange(q.shape[0]) - (q.shape[0] - 1) // 2
    H = np.cos(np.outer(w, i)) @ q
    assert H.max() <= 1.0 + 1e-12 and abs(H[0] - 1.0) < 5e-3
    assert np.abs(H[w > 2 * np.pi * 1500.0 / FS]).max() < 0.01  # stop band


@pytest.mark.parametrize("kind", ["aismc", "pid"])
def test_step_equals_the_fused_loop_and_the_batch(twin, aismc, pid, kind):
    gains = aismc if kind == "aismc" else pid
    plant = ps.digital_twin(dac_bits=0)  # the kernel's voltage is the one applied (one sample later)
    ctrl = with_repetitive(gains, PERIOD, sensor_bandwidth=10e3)
    res = ps.simulate(plant, controller=ctrl, reference=REF, duration=3 * PERIOD, fs=FS)
    state_loop = ctrl.state
    mem_loop = ctrl._m.copy()
    R = REF.sample(res.n_steps, 1 / FS)
    ctrl.reset()
    u = np.array([ctrl.step(res.y[i, 0], R[i, 0], R[i, 1], R[i, 2]) for i in range(res.n_steps)])
    np.testing.assert_array_equal(np.clip(u[:-1], 0.0, 7.5), res.u[1:, 0])
    np.testing.assert_array_equal(ctrl.state, state_loop)
    np.testing.assert_array_equal(ctrl._m, mem_loop)
    # batched == looped, draw by draw (one controller shared by the draws: each gets its own memory)
    b = ps.simulate_batch([twin.true_params("x")] * 2, ctrl, reference=REF, duration=3 * PERIOD, fs=FS,
                          realism=twin.realism, seed=5)
    assert np.all(np.isfinite(b.x)) and not np.array_equal(b.x[:, 0], b.x[:, 1])  # different noise
    one = ps.simulate_batch([twin.true_params("x")], ctrl, reference=REF, duration=3 * PERIOD, fs=FS,
                            realism=twin.realism, seed=5)
    np.testing.assert_array_equal(one.x[:, 0], b.x[:, 0])


def test_the_periodic_error_falls_and_stays_down(twin, aismc, pid):
    """AISMC and PID on the full twin, a 20 Hz sine: the true error of the 10th period is a fraction of the
    error without the stage, and over 20 periods it never grows back above its best by more than 10 % (or
    above the sensor's noise, where it ends for PID)"""
    n = int(round(PERIOD * FS))
    for gains, at_most in ((aismc, 0.5), (pid, 0.05)):
        base = ps.simulate(twin, controller=ps.controllers.family_of(gains).make(gains), reference=REF,
                           duration=20 * PERIOD, fs=FS)
        res = ps.simulate(twin, controller=with_repetitive(gains, PERIOD, sensor_bandwidth=10e3), reference=REF,
                          duration=20 * PERIOD, fs=FS)

        def per_period(r):
            e = (r.x[:, 0] - r.r[:, 0]).reshape(20, n)
            return np.sqrt(np.mean(e ** 2, axis=1))
        e0, e = per_period(base), per_period(res)
        assert e[9] < at_most * e0[9], (gains, e[9], e0[9])
        bound = np.maximum(1.1 * np.minimum.accumulate(e)[9:-1], twin.realism.noise_rms)
        assert np.all(e[10:] <= bound), e


def test_off_by_default_and_switching(aismc):
    ctrl = ps.AISMC(aismc)
    assert ctrl.repetitive is None and ctrl.repetitive_kernel[0][RC_PARAMS["ON"]] == 0.0
    g, m = ctrl.repetitive_kernel
    assert repeat(g, np.array(m), 1e-6, 2e-5, math.nan, math.nan) == 2e-5  # off: the reference passes
    ctrl.repetitive = 0.05  # a period [s]
    assert ctrl.repetitive == RepetitiveParams(period=0.05)
    assert ctrl.repetitive_kernel[1].shape[0] == RC_STATE.size + 1000 + (ctrl.repetitive_kernel[0][RC_PARAMS["M"]]
                                                                         + 1) + 12 + 1
    ctrl.repetitive = {"period": 0.05, "gain": 0.3}
    assert ctrl.repetitive.gain == 0.3
    ctrl.repetitive = None
    assert ctrl.repetitive is None


def test_controller_files_keep_the_stage(aismc, tmp_path):
    ctrl = with_repetitive(aismc, PERIOD, lead=8, sensor_bandwidth=10e3)
    ctrl.supervisor = Supervisor.off()
    save_controller(ctrl, tmp_path / "rc.json")
    back = load_controller(tmp_path / "rc.json")
    assert back.repetitive == ctrl.repetitive and not back.supervisor.enabled
    save_controller(aismc, tmp_path / "plain.json")
    assert load_controller(tmp_path / "plain.json").repetitive is None
    import json

    doc = json.loads((tmp_path / "rc.json").read_text())
    doc["repetitive"]["period"] = 0.05001234  # not a whole number of samples at 20 kHz
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(DataError, match="repetitive.*whole number of samples"):
        load_controller(tmp_path / "bad.json")


@pytest.mark.parametrize("kw, match", [
    ({"period": 0.0}, "period must be > 0"),
    ({"period": 0.05, "gain": 1.5}, "gain must be <= 1"),
    ({"period": 0.05, "gain": 0.0}, "gain must be > 0"),
    ({"period": 0.05, "lead": -1}, "lead must be >= 0"),
    ({"period": 0.05, "lead": 2.5}, "lead must be an integer"),
    ({"period": 0.05, "cutoff": -3.0}, "cutoff must be > 0"),
    ({"period": 0.05, "sensor_bandwidth": 0.0}, "sensor_bandwidth must be > 0"),
    ({"period": "0.05"}, "period must be a number"),
])
def test_bad_settings_are_clear_errors(kw, match):
    with pytest.raises(ParameterError, match=match):
        RepetitiveParams(**kw)


def test_settings_the_stage_cannot_realise(aismc):
    ctrl = ps.AISMC(aismc)
    for value, match in ((0.0500123, "whole number of samples"), (0.001, "too short for the Q filter"),
                         ({"period": 0.05, "cutoff": 6000.0}, "below fs/4"),
                         ((MAX_SAMPLES + 1) / FS, f"at most {MAX_SAMPLES}"),
                         ({"period": 0.05, "extra": 1}, "unknown repetitive field"), ("x", "must be RepetitiveParams")):
        with pytest.raises(ParameterError, match=match):
            ctrl.repetitive = value
    with pytest.raises(ParameterError, match="unknown setting"):
        with_repetitive(aismc, 0.05, gian=0.2)
    with pytest.raises(ParameterError, match="registered family"):
        with_repetitive(object(), 0.05)


def test_c_export_is_bit_identical(aismc, pid, twin, tmp_path, c_compiler):
    from piezostage.deploy import c_source, load_c
    from piezostage.testing import stress_inputs

    for gains in (aismc, pid):
        ctrl = with_repetitive(gains, 0.02, cutoff=1000.0, lead=5, sensor_bandwidth=10e3)
        ctrl.supervisor = Supervisor.off()  # the stress inputs' offset bursts would trip it
        c = load_c(ctrl, "rc", build_dir=tmp_path / type(gains).__name__, cc=c_compiler)
        y, R = stress_inputs(gains, twin, fs=FS, duration=0.2)  # 10 periods, NaN and inf samples, saturation
        for given in (True, False):
            Rg = R if given else np.where(np.arange(3) == 0, R, np.nan)
            ctrl.reset()
            u = np.array([ctrl.step(y[k], Rg[k, 0], Rg[k, 1], Rg[k, 2]) for k in range(y.shape[0])])
            c.reset()
            uc, _ = c.run(y, Rg[:, 0], Rg[:, 1], Rg[:, 2])
            np.testing.assert_array_equal(uc, u)
            np.testing.assert_array_equal(c.repetitive_state, ctrl._m)
            np.testing.assert_array_equal(c.state, ctrl.state)
            assert np.any(ctrl._m[RC_STATE.size:] != 0.0), "the stage learned"
        header, _ = c_source(ctrl, "rc")
        assert "period = 0.02" in header and "RC_N_STATE" in header


def test_cli_design_writes_the_stage(tmp_path, capsys):
    from piezostage.cli import main

    out = tmp_path / "c.json"
    assert main(["design", "twin", "--family", "pid", "--out", str(out), "--repetitive-period", "0.25",
                 "--repetitive-lead", "10", "--repetitive-sensor-bandwidth", "10000"]) == 0
    assert "repetitive stage" in capsys.readouterr().out
    rc = load_controller(out).repetitive
    assert rc == RepetitiveParams(period=0.25, lead=10, sensor_bandwidth=10e3)
    for args, match in ((["--repetitive-period", "0.2500123"], "--repetitive-period: .*whole number of samples"),
                        (["--repetitive-gain", "0.3"], "--repetitive-gain needs --repetitive-period"),
                        (["--repetitive-period", "0.25", "--repetitive-gain", "2"], "gain must be <= 1")):
        code = main(["design", "twin", "--family", "pid", "--out", str(tmp_path / "x.json"), *args])
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert __import__("re").search(match, err), err
    assert not (tmp_path / "x.json").exists()


def test_monte_carlo_runs_the_stage_on_every_draw(twin, aismc):
    from piezostage.scale._study import controller_record

    plain, rc = ps.AISMC(aismc), with_repetitive(aismc, PERIOD, sensor_bandwidth=10e3)
    kw = dict(reference=REF, duration=12 * PERIOD, draws=2, plant=twin, fs=FS, window=10 * PERIOD)
    e0 = ps.scale.monte_carlo(plain, "k=0.05:uniform", **kw).metrics["e_rms_permille"]
    e = ps.scale.monte_carlo(rc, "k=0.05:uniform", **kw).metrics["e_rms_permille"]
    # the stage learns on every draw (of the nominal model +-5 % k); over these 12 periods from rest less than on
    # the twin: the default AISMC's stiffness estimate still drifts (not periodic, so not learned)
    assert np.all(e < 0.9 * e0), (e, e0)
    assert "repetitive" not in controller_record(plain)
    assert controller_record(rc)["repetitive"] == rc.repetitive.to_dict()


def test_cli_design_chooses_the_lead(tmp_path, capsys):
    from piezostage.cli import main

    out = tmp_path / "c.json"
    assert main(["design", "twin", "--family", "pid", "--out", str(out), "--repetitive-period", "0.25",
                 "--repetitive-lead", "auto"]) == 0
    import re

    printed = capsys.readouterr().out
    rho = float(re.search(r"repetitive convergence rho \(lead auto\)\W+([0-9.]+)", printed).group(1))
    assert rho < 1.0, printed
    rc = load_controller(out).repetitive
    assert 0 <= rc.lead <= 40 and rc.period == 0.25 and rc.gain == 0.5
    assert main(["design", "twin", "--family", "pid", "--out", str(out), "--repetitive-period", "0.25",
                 "--repetitive-lead", "soon"]) == 2
    assert "--repetitive-lead must be a whole number of samples or 'auto'" in capsys.readouterr().err
