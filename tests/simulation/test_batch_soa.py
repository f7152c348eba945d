"""The vectorised batch (time-major SoA, draws innermost) is bitwise the scalar closed loop, draw by draw:
several controller families, the realism items (noise included), a diverging draw and a supervisor
trip; the metrics-only mode streams the window's metrics in time blocks without trajectories."""

import dataclasses
import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.pid import PARAMS as PID_PARAMS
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
def test_batch_is_bitwise_the_scalar_loop(twin, realism_name, monkeypatch):
    # the noise drawn in threads however few the samples
    monkeypatch.setattr(engine, "_THREADED_NOISE", 1)
    realism = REALISMS[realism_name](twin)
    nom = twin.nominal_params("x")
    rng = np.random.default_rng(3)
    # 19 draws in one chunk: a full vector block of 16 lanes, then a block that runs 8 of its lanes (3 draws)
    assert _kernels.LANES == 16 and _kernels.LANE_STEP == 8
    plants = [nom.replace(m=nom.m * (1 + 0.1 * rng.uniform(-1, 1)), k=nom.k * (1 + 0.1 * rng.uniform(-1, 1)))
              for _ in range(19)]
    ref = ps.multi_reference()
    n_steps = 600
    R = ref.sample(n_steps, 1 / FS)
    for name, ctrl in _controllers(twin).items():
        res = ps.simulate_batch(plants, ctrl, reference=ref, duration=n_steps / FS, fs=FS, realism=realism, seed=7,
                                chunk=24)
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
        # bit for bit: the sum of e^2 streamed in numpy's pairwise order, across the blocks
        assert met.metrics["e_rms"][b] == math.sqrt(np.mean(e * e))
        assert met.metrics["du_std"][b] == pytest.approx(np.std(np.diff(u)), rel=1e-12, abs=0)
        assert met.metrics["e_rms"][b] > 0 and met.metrics["du_std"][b] > 0
    # a failed draw has no metrics
    bad = ps.PID(ps.PIDGains(fs=FS, kp=-5e7, u_min=-1e6, u_max=1e6))
    big = StageParams(u_min=-1e6, u_max=1e6)
    res = ps.simulate_batch([big], bad, reference=1e-6, duration=0.06, fs=FS, record="metrics", raise_on_failure=False)
    assert res.status[0, 0] != _kernels.OK and np.isnan(res.metrics["e_rms"][0])


@pytest.mark.parametrize("n", [2, 7, 8, 13, 128, 129, 300, 1000, 4097, 10000, 123457])
def test_pairwise_plan_is_numpys_summation_order(n):
    """the leaves tile the window; each leaf's sum onto its stack row, the folds as documented, gives
    np.sum bit for bit (a leaf of <= 128 values is one of numpy's 8-accumulator blocks)"""
    w0 = 17
    plan = _kernels.pairwise_plan(w0, n)
    assert plan[0, 0] == w0 and np.array_equal(plan[1:, 0], plan[:-1, 0] + plan[:-1, 1])
    assert plan[-1, 0] + plan[-1, 1] == w0 + n and np.all(plan[:, 1] <= _kernels.PW_BLOCK)
    v = np.random.default_rng(n).standard_normal(n) ** 2 * 1e-14
    stack = np.zeros(_kernels.n_stack_rows(plan))
    for first, m, row, folds in plan:
        stack[row] = np.sum(v[first - w0: first - w0 + m])
        for j in range(folds):
            stack[row - j - 1] = stack[row - j - 1] + stack[row - j]
    assert stack[0] == np.sum(v) and stack[0] / n == np.mean(v)
    # a sum in another order differs (the test can tell the orders apart)
    if n >= 300:
        assert math.fsum(v) != np.sum(v) or sum(v.tolist()) != np.sum(v)


@pytest.mark.parametrize("left", [2, 5, 8, 133])
def test_metrics_only_e_rms_is_bitwise_for_short_windows(twin, left):
    """windows of fewer than 8, exactly 8 and 133 samples (a leaf's 8-way part and its remainder)"""
    nom = twin.nominal_params("x")
    ctrl = ps.AISMC(ps.design_aismc(twin, fs=FS))
    kw = dict(reference=ps.multi_reference(), duration=0.01, fs=FS, realism=twin.realism.replace(mismatch=None), seed=2)
    full = ps.simulate_batch([nom, nom.replace(m=nom.m * 1.2)], ctrl, **kw)
    n_steps = full.x.shape[0]
    met = ps.simulate_batch([nom, nom.replace(m=nom.m * 1.2)], ctrl, record="metrics",
                            window=(n_steps - left) / FS, **kw)
    for b in range(2):
        e = full.x[n_steps - left:, b] - full.r[n_steps - left:]
        assert e.size == left and met.metrics["e_rms"][b] == math.sqrt(np.mean(e * e))


def test_bad_batch_options():
    p = StageParams()
    ctrl = ps.PID(ps.PIDGains(fs=FS, ki=2e7))
    with pytest.raises(ps.ParameterError, match="record"):
        ps.simulate_batch([p], ctrl, reference=1e-6, duration=0.01, fs=FS, record="all")
    with pytest.raises(ps.ParameterError, match="window"):
        ps.simulate_batch([p], ctrl, reference=1e-6, duration=0.01, fs=FS, record="metrics", window=0.01)


@pytest.mark.parametrize("threads", [1, 2, 3, 40])
def test_noise_drawn_in_threads_is_each_draws_stream(threads, monkeypatch):
    """column b of the noise is rms times the stream of generator b, in one thread or several, for a block
    shorter than the buffers and across blocks"""
    monkeypatch.setattr(engine, "_THREADED_NOISE", 1)
    n_b, rms = 7, 3e-9
    rngs = [np.random.default_rng([5, b]) for b in range(n_b)]
    drawn, noise = np.empty((n_b, 50)), np.empty((50, n_b))
    got = []
    for n in (50, 30):
        engine._draw_noise(rngs, drawn, noise, n, rms, threads)
        got.append(noise[:n].copy())
    for b in range(n_b):
        want = np.random.default_rng([5, b]).standard_normal(80) * rms
        assert np.array_equal(np.concatenate([g[:, b] for g in got]), want), b


def _direct_batch(kind, ctrls, P, R, noise, u_init, splits, chunk, nan_kp):
    """``_kernels.closed_loop_batch`` called directly on the packed columns P (n_p, n_b), which may differ
    per draw in every realism item (simulate_batch shares them), over the time blocks ``splits``"""
    n_steps, n_b = noise.shape
    C = engine._stack_padded([c.kernel.params for c in ctrls])
    C[nan_kp, PID_PARAMS["KP"]] = np.nan  # a NaN voltage from the first step
    S = engine._stack_padded([c.kernel.state0 for c in ctrls])
    Q, W = engine._supervisors(ctrls)
    G, M = engine._repetitive_rows(ctrls)
    X = np.ascontiguousarray(engine.initial_state(P.T, u_init).T)
    ua, buf = u_init.copy(), input_state(P.T, u_init)
    status = np.zeros((2, n_b), dtype=np.int64)
    status[1] = n_steps
    plan = _kernels.pairwise_plan(0, n_steps)
    acc = np.zeros((_kernels.N_ACC + _kernels.n_stack_rows(plan), n_b))
    out_x, out_u = np.empty((n_steps, n_b)), np.empty((n_steps, n_b))
    for lo, hi in zip((0,) + splits, splits + (n_steps,)):
        _kernels.closed_loop_batch(kind, C, S, Q, W, G, M, P, R[lo:hi], noise[lo:hi], ua, buf, X, lo, 1 / FS, 10,
                                   engine.X_LIMIT, chunk, out_x[lo:hi], out_u[lo:hi], status, 0, 1e-4, acc,
                                   plan)
    return out_x, out_u, status, acc


def _scalar_column(kind, ctrl, p_row, R, noise_col, u_init, nan_kp=False):
    """one draw on the scalar loop with its packed column and noise: (x, u, status, step)"""
    n_steps = R.shape[0]
    P = p_row[None, :].copy()
    ctrl.reset()
    k = ctrl.kernel
    C = k.params[None, :].copy()
    if nan_kp:
        C[0, PID_PARAMS["KP"]] = np.nan
    Q, W = engine._supervisors([ctrl])
    G, M = engine._repetitive_rows([ctrl])
    out_y, out_u = np.zeros((n_steps, 1)), np.zeros((n_steps, 1))
    out_x = np.zeros((n_steps, 1, N_PLANT_X))
    u0 = np.array([u_init])
    status, step = _kernels.closed_loop(kind, C, k.state0[None, :].copy(), Q, W, G, M, P,
                                        np.zeros((1, 1)), np.ascontiguousarray(R[:, None, :]),
                                        np.ascontiguousarray(noise_col[:, None]), np.zeros((n_steps, 1)), u0.copy(),
                                        input_state(P, u0), engine.initial_state(P, u0), 0, 1 / FS, 10, engine.X_LIMIT,
                                        out_y, out_u, out_x, np.zeros(0, dtype=np.int64), np.empty((n_steps, 1, 0)))
    x = out_x[:, 0, 0] + out_x[:, 0, 3] + out_x[:, 0, 7] + out_x[:, 0, 8]
    return x, out_u[:, 0], status, step


def test_vector_block_with_per_draw_input_chains_and_failures_mid_block(twin):
    """the vectorised sampling, input chain, metrics and failure check of a block: draws whose columns differ in
    every input-chain item (delay 0-7 with the delay line's slot carried across time blocks that do not start at a
    multiple of it, slew, DAC/ADC on and off, 0-3 input plays, creep and contact in some lanes only), sensor noise,
    and draws that fail (a non-finite controller output at the first step, divergences later) while the others of
    their block go on: every draw's trajectory, status, step and metrics are the scalar loop's"""
    nom = twin.nominal_params("x")
    base = twin.realism.replace(mismatch=None, noise_rms=0.0)
    realisms = [base, base.replace(delay_samples=0, dac_bits=0, adc_bits=0, slew_rate=2e4),
                base.replace(delay_samples=3, input_play=((0.2, 0.1), (0.6, 0.1))),
                base.replace(delay_samples=7, creep_amplitude=0.02, sensor_bandwidth=0.0),
                base.replace(delay_samples=2, contact_stiffness=0.5, contact_position=8e-6, contact_damping=5.0,
                             input_play=((0.3, 0.05),), slew_rate=5e4),
                base.replace(delay_samples=5, input_play=((0.1, 0.05), (0.4, 0.05), (0.9, 0.05)), adc_bits=12)]
    good = ps.PID(ps.design_pid(nom, fs=FS))
    big = StageParams(u_min=-1e6, u_max=1e6)
    unstable = lambda kp: ps.PID(ps.PIDGains(fs=FS, kp=kp, u_min=-1e6, u_max=1e6))  # noqa: E731
    draws = [(nom.replace(k=nom.k * (1 + 0.01 * i)), realisms[i % len(realisms)], good) for i in range(13)]
    # unstable loops that fail in the first, second and third time block
    draws[2] = (big, ps.Realism.ideal(), unstable(2.8e5))
    draws[5] = (nom, realisms[1], ps.PID(ps.PIDGains(fs=FS, kp=1.0)))  # its kp set to NaN below
    draws[8] = (big.replace(m=big.m * 0.9), ps.Realism.ideal(), unstable(2.5e5))
    draws[11] = (big.replace(m=big.m * 0.9), ps.Realism.ideal(), unstable(2.8e5))
    P = np.ascontiguousarray(np.stack([pack_plant(p, r) for p, r, _ in draws], axis=1))
    u_init = np.array([0.0 if p is big or p.u_min < -1e5 else p.u_min for p, _, _ in draws])
    n_steps = 500
    R = ps.multi_reference().sample(n_steps, 1 / FS)
    noise = np.random.default_rng(11).standard_normal((n_steps, len(draws))) * 2e-9
    kind = builtin_kind(good.kernel.step)
    refs = [_scalar_column(kind, c, P[:, b], R, noise[:, b], u_init[b], b == 5) for b, (_, _, c) in enumerate(draws)]
    assert refs[5][2] == _kernels.NONFINITE_CONTROL and refs[5][3] == 0
    assert {refs[b][2] for b in (2, 8, 11)} == {_kernels.NONFINITE_STATE, _kernels.DIVERGED}
    assert 0 < refs[11][3] < 137 < refs[8][3] < 330 < refs[2][3] < n_steps
    assert all(r[2] == _kernels.OK for b, r in enumerate(refs) if b not in (2, 5, 8, 11))
    for chunk in (8, 16):  # 2 chunks of a block that runs 8 lanes, 1 chunk of a block that runs 16 (13 draws)
        for _, _, c in draws:
            c.reset()
        out_x, out_u, status, acc = _direct_batch(kind, [c for _, _, c in draws], P, R, noise, u_init, (137, 330),
                                                  chunk, 5)
        for b, (x, u, st, step) in enumerate(refs):
            assert (status[0, b], status[1, b]) == (st, step), b
            n = step + 1 if st != _kernels.OK else n_steps
            assert np.array_equal(out_x[:n, b], x[:n]) and np.all(np.isnan(out_x[n:, b])), b
            if st == _kernels.NONFINITE_CONTROL:
                assert np.array_equal(out_u[:step, b], u[:step]) and np.all(np.isnan(out_u[step:, b]))
            else:
                assert np.array_equal(out_u[:n, b], u[:n]) and np.all(np.isnan(out_u[n:, b])), b
            if st == _kernels.OK:
                e = x - R[:, 0]
                assert acc[_kernels.A_N, b] == n_steps and acc[_kernels.A_EMAX, b] == np.max(np.abs(e))
                assert acc[_kernels.N_ACC, b] == np.sum(e * e)
