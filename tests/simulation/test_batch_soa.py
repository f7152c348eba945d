"""The vectorised batch (time-major SoA, draws innermost) is bitwise the scalar closed loop, draw by draw:
several controller families, the realism items (noise included), a diverging draw and a supervisor
trip; the metrics-only mode streams the window's metrics in time blocks without trajectories."""

import dataclasses
import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.registry import builtin_kind
from piezostage.models import StageParams
from piezostage.models._kernels import N_PLANT_X, input_state, pack_plant
from piezostage.simulation import _kernels, engine

FS = 20e3


def scalar_reference(plant, ctrl, realism, R, seed, b, n_steps):
    """draw b on the scalar path (``_kernels.closed_loop``, the loop of ``simulate``) with the batch's noise
    stream: (x, u, status, step, trip) up to the end or the failure"""
    P = pack_plant(plant, realism)[None, :]
    noise = (np.random.default_rng([seed, b]).standard_normal(n_steps) * realism.noise_rms)[:, None]
    u_init = np.array([plant.u_min])
    X = engine.initial_state(P, u_init)
    ctrl.reset()
    k = ctrl.kernel
    Q, W = engine._supervisors([ctrl])
    G, M = engine._repetitive_rows([ctrl])
    C, S = k.params[None, :].copy(), k.state0[None, :].copy()
    out_y, out_u = np.zeros((n_steps, 1)), np.zeros((n_steps, 1))
    out_x = np.zeros((n_steps, 1, N_PLANT_X))  # rows past a failure stay 0
    out_mon = np.empty((n_steps, 1, 0))
    status, step = _kernels.closed_loop(builtin_kind(k.step), C, S, Q, W, G, M, P, np.zeros((1, 1)),
                                        np.ascontiguousarray(R[:, None, :]), np.ascontiguousarray(noise),
                                        np.zeros((n_steps, 1)), u_init.copy(), input_state(P, u_init), X, 0,
                                        1 / FS, 10, engine.X_LIMIT, out_y, out_u, out_x, np.zeros(0, dtype=np.int64),
                                        out_mon)
    x = out_x[:, 0, 0] + out_x[:, 0, 3] + out_x[:, 0, 7] + out_x[:, 0, 8]
    return x, out_u[:, 0], status, step, engine.status_of(W[0])


@pytest.fixture(scope="module")
def twin():
    return ps.digital_twin()


def _controllers(twin):
    nom = twin.nominal_params("x")
    return {"aismc": ps.AISMC(ps.design_aismc(twin, fs=FS)), "pid": ps.PID(ps.design_pid(nom, fs=FS)),
            "smc": ps.SMC(ps.design_smc(nom, fs=FS))}


REALISMS = {
    "twin": lambda tw: tw.realism.replace(mismatch=None),   # noise, quantisation, delay, lags, mode, creep
    "payload-contact-play": lambda tw: tw.realism.replace(mismatch=None, payload_mass=0.002, contact_stiffness=0.5,
                                                        contact_position=8e-6, contact_damping=5.0,
                                                        input_play=((0.2, 0.1), (0.6, 0.1))),
}


@pytest.mark.parametrize("realism_name", sorted(REALISMS))
def test_batch_is_bitwise_the_scalar_loop(twin, realism_name):
    realism = REALISMS[realism_name](twin)
    nom = twin.nominal_params("x")
    rng = np.random.default_rng(3)
    # 11 draws: more than one vector block, the last one partly filled
    plants = [nom.replace(m=nom.m * (1 + 0.1 * rng.uniform(-1, 1)), k=nom.k * (1 + 0.1 * rng.uniform(-1, 1)))
              for _ in range(11)]
    ref = ps.multi_reference()
    n_steps = 600
    R = ref.sample(n_steps, 1 / FS)
    for name, ctrl in _controllers(twin).items():
        res = ps.simulate_batch(plants, ctrl, reference=ref, duration=n_steps / FS, fs=FS, realism=realism, seed=7,
                                chunk=8)
        for b, p in enumerate(plants):
            x, u, status, step, trip = scalar_reference(p, ctrl, realism, R, 7, b, n_steps)
            assert status == _kernels.OK, (name, b)
            assert np.array_equal(res.x[:, b], x) and np.array_equal(res.u[:, b], u), (name, realism_name, b)
            assert tuple(res.trip[:, b]) == trip


def test_batch_with_different_play_counts_is_bitwise_the_scalar_loop(twin):
    """AISMC and PID draws whose controllers invert different counts of input plays (0 to 8) in the same
    vector blocks (the plays loop of the lane forms masked per lane), on a plant with input plays"""
    plays = ((0.6, 0.08), (0.25, 0.10), (2.0, 0.04), (1.2, 0.06), (0.4, 0.03), (0.9, 0.02), (1.6, 0.02), (3.0, 0.01))
    counts = [0, 2, 8, 1, 4, 0, 3, 5, 8, 2]
    realism = REALISMS["payload-contact-play"](twin)
    nom = twin.nominal_params("x")
    plants = [nom.replace(k=nom.k * (1 + 0.02 * i)) for i in range(len(counts))]
    ref = ps.multi_reference()
    n_steps = 400
    R = ref.sample(n_steps, 1 / FS)
    a = ps.design_aismc(twin, fs=FS, auto=False)
    pid = ps.design_pid(nom, fs=FS)
    for make in (lambda n: ps.AISMC(a.replace(input_play=plays[:n])),
                 lambda n: ps.PID(dataclasses.replace(pid, input_play=plays[:n]))):
        ctrls = [make(n) for n in counts]
        res = ps.simulate_batch(plants, ctrls, reference=ref, duration=n_steps / FS, fs=FS, realism=realism, seed=5)
        for b, (p, c) in enumerate(zip(plants, ctrls)):
            x, u, status, _, trip = scalar_reference(p, c, realism, R, 5, b, n_steps)
            assert status == _kernels.OK and tuple(res.trip[:, b]) == trip
            assert np.array_equal(res.x[:, b], x) and np.array_equal(res.u[:, b], u), (type(c).__name__, b)


def test_failing_draw_and_supervisor_trip_match_the_scalar_loop(twin):
    realism = twin.realism.replace(mismatch=None)
    nom = twin.nominal_params("x")
    # a destabilising positive feedback diverges; AISMC at 3x the bandwidth trips its supervisor
    big = StageParams(u_min=-1e6, u_max=1e6)
    bad = ps.PID(ps.PIDGains(fs=FS, kp=-5e7, u_min=-1e6, u_max=1e6))
    n_steps = 1200
    R = np.zeros((n_steps, 3))
    R[:, 0] = 1e-6
    res = ps.simulate_batch([big, big.replace(m=big.m * 1.05), big], [bad, bad, bad], reference=R,
                            duration=n_steps / FS, fs=FS, raise_on_failure=False)
    assert np.all(res.status[0] != _kernels.OK)
    for b, p in enumerate([big, big.replace(m=big.m * 1.05), big]):
        x, u, status, step, _ = scalar_reference(p, bad, ps.Realism.ideal(), R, 0, b, n_steps)
        assert (res.status[0, b], res.status[1, b]) == (status, step)
        assert np.array_equal(res.x[: step + 1, b], x[: step + 1]) and np.array_equal(res.u[: step + 1, b], u[: step + 1])
        assert np.all(np.isnan(res.x[step + 1:, b]))
    with pytest.raises(ps.SimulationError, match="batch draw 0 failed"):
        ps.simulate_batch([big], bad, reference=R, duration=n_steps / FS, fs=FS)

    good = ps.AISMC(ps.design_aismc(twin, fs=FS))
    unstable = ps.AISMC(ps.design_aismc(twin, fs=FS, bandwidth=3 * good.gains.f_n, auto=False))
    ref = ps.transient_reference()
    n_steps = 400
    R = ref.sample(n_steps, 1 / FS)
    res = ps.simulate_batch([nom] * 3, [good, unstable, good], reference=ref, duration=n_steps / FS, fs=FS,
                            realism=realism, seed=2)
    assert list(res.tripped) == [False, True, False]
    for b, c in enumerate([good, unstable, good]):
        x, u, status, _, trip = scalar_reference(nom, c, realism, R, 2, b, n_steps)
        assert status == _kernels.OK and tuple(res.trip[:, b]) == trip
        assert np.array_equal(res.x[:, b], x) and np.array_equal(res.u[:, b], u)


def test_metrics_only_streams_the_windows_metrics(twin, monkeypatch):
    realism = twin.realism.replace(mismatch=None)
    nom = twin.nominal_params("x")
    plants = [nom.replace(k=nom.k * f) for f in (0.9, 1.0, 1.1)]
    ctrl = ps.AISMC(ps.design_aismc(twin, fs=FS))
    ref = ps.multi_reference()
    kw = dict(reference=ref, duration=0.03, fs=FS, realism=realism, seed=4)
    full = ps.simulate_batch(plants, ctrl, **kw)
    # blocks of 37 steps: the noise streams and the carried states continue across the blocks
    monkeypatch.setattr(engine, "_BLOCK_SAMPLES", 37 * len(plants))
    met = ps.simulate_batch(plants, ctrl, record="metrics", **kw)
    assert met.x.shape == (0, 3) and met.metrics is not None and full.metrics is None
    w0 = full.x.shape[0] // 2
    for b in range(3):
        e = full.x[w0:, b] - full.r[w0:]
        u = full.u[w0:, b]
        assert met.metrics["e_max"][b] == np.max(np.abs(e))
        assert met.metrics["sat_frac"][b] == np.mean((u <= nom.u_min + 1e-4) | (u >= nom.u_max - 1e-4))
        assert met.metrics["e_rms"][b] == pytest.approx(math.sqrt(np.mean(e * e)), rel=1e-12, abs=0)
        assert met.metrics["du_std"][b] == pytest.approx(np.std(np.diff(u)), rel=1e-12, abs=0)
        assert met.metrics["e_rms"][b] > 0 and met.metrics["du_std"][b] > 0
    # a failed draw has no metrics
    bad = ps.PID(ps.PIDGains(fs=FS, kp=-5e7, u_min=-1e6, u_max=1e6))
    big = StageParams(u_min=-1e6, u_max=1e6)
    res = ps.simulate_batch([big], bad, reference=1e-6, duration=0.06, fs=FS, record="metrics", raise_on_failure=False)
    assert res.status[0, 0] != _kernels.OK and np.isnan(res.metrics["e_rms"][0])


def test_bad_batch_options():
    p = StageParams()
    ctrl = ps.PID(ps.PIDGains(fs=FS, ki=2e7))
    with pytest.raises(ps.ParameterError, match="record"):
        ps.simulate_batch([p], ctrl, reference=1e-6, duration=0.01, fs=FS, record="all")
    with pytest.raises(ps.ParameterError, match="window"):
        ps.simulate_batch([p], ctrl, reference=1e-6, duration=0.01, fs=FS, record="metrics", window=0.01)
