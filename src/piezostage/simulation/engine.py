"""The Python boundary of the sampled-data simulator: validation, packing, status checks."""

from __future__ import annotations

import math
import numbers

import numpy as np

from .._validation import integer, real
from ..controllers.registry import builtin_kind
from ..controllers.base import KernelController
from ..controllers.openloop import OpenLoop
from ..controllers.supervisor import status_of
from ..errors import ParameterError, SimulationError
from ..models._kernels import (N_PLANT_X, P_AMP_W, P_KAPPA2, SC1, SC2, SQ, SQD, STATE_NAMES, SUA, SX, SYS,
                               fastest_rates, input_state, pack_plants)
from ..models.params import StageParams
from ..models.twin import AXES, Realism, Stage
from ..signals.base import Signal
from . import _kernels
from .results import BatchResult, SimulationResult

__all__ = ["simulate", "simulate_batch", "FS_RANGE", "DEFAULT_FS", "DEFAULT_SUBSTEPS"]

FS_RANGE = (1e3, 1e5)
DEFAULT_FS = 20e3
DEFAULT_SUBSTEPS = 10
#: |x| beyond this is reported as divergence [m]
X_LIMIT = 0.01
#: RK4 step times the fastest plant rate must stay below this (RK4's stability limit is 2.78)
_RK4_MARGIN = 1.5


def _as_stage(plant) -> Stage:
    if isinstance(plant, Stage):
        return plant
    if isinstance(plant, StageParams):
        return Stage(x=plant, y=plant, z=plant, realism=Realism.ideal(), name="user-params")
    raise ParameterError(f"plant must be a Stage (e.g. piezostage.digital_twin()) or StageParams, got {type(plant).__name__}")


def _axes(axis) -> tuple[str, ...]:
    axes = (axis,) if isinstance(axis, str) else tuple(axis)
    if not axes:
        raise ParameterError("axis must name at least one of 'x', 'y', 'z'")
    for a in axes:
        if a not in AXES:
            raise ParameterError(f"axis must be one of 'x', 'y', 'z', got {a!r}")
    if len(set(axes)) != len(axes):
        raise ParameterError(f"axis lists an axis twice: {axes}")
    return axes


def _per_axis(name, value, axes):
    if isinstance(value, dict):
        missing = [a for a in axes if a not in value]
        if missing:
            raise ParameterError(f"{name} has no entry for axis {missing[0]!r}; keys: {sorted(value)}")
        return [value[a] for a in axes]
    return [value] * len(axes)


def _sample(name, sig, n_steps, dt, *, value_only: bool = False) -> np.ndarray:
    """(n_steps, 3) samples of value and derivatives at t_k = k dt; NaN derivatives mean "not given"
    (``value_only``: an excitation, whose derivatives nobody reads, is evaluated for its value only)"""
    if isinstance(sig, Signal) and value_only:
        out = np.full((n_steps, 3), np.nan)
        out[:, 0] = sig(np.arange(n_steps) * dt)
    elif isinstance(sig, Signal):
        out = sig.sample(n_steps, dt)
    elif isinstance(sig, numbers.Real):
        out = np.zeros((n_steps, 3))
        out[:, 0] = float(sig)
    else:
        arr = np.asarray(sig, dtype=float)
        if arr.ndim == 1:
            if arr.shape[0] < n_steps:
                raise ParameterError(f"{name} has {arr.shape[0]} samples, the run needs {n_steps}")
            # samples only: the derivatives are "not given" (NaN), so controllers derive them
            out = np.full((n_steps, 3), np.nan)
            out[:, 0] = arr[:n_steps]
        elif arr.ndim == 2 and arr.shape[1] == 3 and arr.shape[0] >= n_steps:
            out = arr[:n_steps].copy()
        else:
            raise ParameterError(f"{name} must be a Signal, a number, an (n,) array or an (n, 3) array, got shape {arr.shape}")
    if not (np.all(np.isfinite(out[:, 0])) and not np.any(np.isinf(out[:, 1:]))):
        bad_rows = ~np.isfinite(out[:, 0]) | np.any(np.isinf(out[:, 1:]), axis=1)
        bad = int(np.flatnonzero(bad_rows)[0])
        raise ParameterError(f"{name} is not finite at sample {bad} (t = {bad * dt:g} s)")
    return out


def _timing(duration, fs, substeps):
    """validated (fs, substeps, dt, n_steps) of a run"""
    duration = real("duration", duration, positive=True)
    fs = real("fs", fs, low=FS_RANGE[0], high=FS_RANGE[1])
    substeps = DEFAULT_SUBSTEPS if substeps is None else integer("substeps", substeps, low=1, high=1000)
    n_steps = int(round(duration * fs))
    if n_steps < 1:
        raise ParameterError(f"duration={duration!r} s is shorter than one sample at fs={fs:g} Hz")
    if n_steps > 50_000_000:
        raise ParameterError(f"duration*fs = {n_steps} samples is too many (limit 5e7)")
    return fs, substeps, 1.0 / fs, n_steps


def _check_controllers(ctrls, dt, what) -> None:
    """every controller is a kernel controller at the run's rate, all of one type"""
    for c in ctrls:
        if not isinstance(c, KernelController):
            raise ParameterError(f"controller must be a piezostage controller (KernelController), got {type(c).__name__}")
        if abs(c.dt - dt) > 1e-9 * dt:
            raise ParameterError(f"controller runs at {1 / c.dt:g} Hz but the simulation at fs={1 / dt:g} Hz; design it for that rate")
    if len({c.kernel.step for c in ctrls}) != 1:
        raise ParameterError(f"all {what} of one run must use the same controller type")


def _stack_padded(rows) -> np.ndarray:
    """rows of possibly different lengths (e.g. lqr and fixed-time gain tables) as one zero-padded array;
    a kernel only reads the entries its own layout defines"""
    out = np.zeros((len(rows), max(r.shape[0] for r in rows)))
    for i, r in enumerate(rows):
        out[i, : r.shape[0]] = r
    return out


def _rows(ctrls, get) -> tuple[np.ndarray, ...]:
    """the arrays of the tuple ``get(c)`` of every controller, each as one zero-padded row per controller
    (``get`` called once when all are the same object, as for a batch of draws under one controller)"""
    if len(ctrls) > 1 and all(c is ctrls[0] for c in ctrls):
        return tuple(np.repeat(_stack_padded([a]), len(ctrls), axis=0) for a in get(ctrls[0]))
    return tuple(_stack_padded(list(rows)) for rows in zip(*(get(c) for c in ctrls)))


def _supervisors(ctrls) -> tuple[np.ndarray, np.ndarray]:
    """(Q, W): the supervisors' packed parameters and initial states, one row per controller"""
    return _rows(ctrls, lambda c: c.supervisor_kernel)


def _repetitive_rows(ctrls) -> tuple[np.ndarray, np.ndarray]:
    """(G, M): the repetitive stages' packed parameters and initial states, one zero-padded row per controller"""
    return _rows(ctrls, lambda c: c.repetitive_kernel)


def _loop_for(step, builtin_loop, custom_loop):
    """(step argument, compiled loop): built-in kernels by kind through the cached loop"""
    kind = builtin_kind(step)
    return (kind, builtin_loop) if kind >= 0 else (step, custom_loop)


def coupling_gains(stage: Stage, axes, true) -> np.ndarray:
    """force coupling gains Kf [N/m] between the simulated ``axes`` (force on axis i = sum_j Kf[i, j] x_j),
    from the stage's coupling shape and the true stiffnesses ``true[axis].k``"""
    kap = stage.coupling_matrix()
    idx = [AXES.index(a) for a in axes]
    return np.array([[kap[i, j] * true[AXES[i]].k for j in idx] for i in idx])


def initial_state(P: np.ndarray, u_init: np.ndarray, x0=None) -> np.ndarray:
    """the (n_ax, N_PLANT_X) plant state at t = 0 for the packed rows ``P``: at rest (or ``x0``; the
    states of a switched-off realism item are held, a switched-off mode starts with zero velocity),
    the amplifier on ``u_init`` [V], the sensor lag on the true output"""
    n_ax = P.shape[0]
    if x0 is None:
        X = np.zeros((n_ax, N_PLANT_X))
    else:
        X = np.array(x0, dtype=float).reshape(n_ax, N_PLANT_X)
        if not np.all(np.isfinite(X)):
            raise ParameterError("x0 must be finite")
        X[:, SQD] = np.where(P[:, P_KAPPA2] > 0, X[:, SQD], 0.0)
    X[:, SUA] = np.where(P[:, P_AMP_W] > 0, u_init, X[:, SUA])
    X[:, SYS] = X[:, SX] + X[:, SQ] + X[:, SC1] + X[:, SC2]
    return X


def check_rate(fs, substeps, rows) -> None:
    """raise if the RK4 step dt/substeps cannot resolve the fastest plant dynamics"""
    h = 1.0 / fs / substeps
    rate = float(np.max(fastest_rates(np.asarray(rows))))
    if not math.isfinite(rate):
        raise ParameterError(f"the plant's fastest dynamics are not finite ({rate}): its mass, stiffness, damping or "
                             "friction coefficients give no real rate")
    if h * rate > _RK4_MARGIN:
        need = math.ceil(rate / fs / _RK4_MARGIN)
        raise ParameterError(f"substeps={substeps} at fs={fs:g} Hz gives an RK4 step of {h * 1e6:.3g} us, too long for the "
                             f"plant's fastest dynamics ({rate / 2 / math.pi:.4g} Hz); use substeps >= {need}")


def simulate(plant, *, duration: float, fs: float = DEFAULT_FS, substeps: int | None = None,
             controller=None, reference=None, excitation=None, axis="x", seed: int = 0,
             external_force=None, u0: float | None = None, x0=None, progress=None,
             feedforward=None) -> SimulationResult:
    """Simulate the sampled-data loop on ``plant`` (a :class:`Stage` or :class:`StageParams`).

    Open loop: give ``excitation`` (a voltage :class:`Signal`, number or per-sample array, V).
    Closed loop: give ``controller`` (a :class:`KernelController`) and ``reference`` (m). For several
    axes pass ``axis=("x", "y")`` and per-axis dicts for controller/reference/excitation; the axes are
    co-simulated with the stage's cross-coupling. ``external_force`` is an optional (n, n_ax) force
    [N] added to each axis (e.g. a proxy of an axis that is not simulated). The result keeps the two
    inputs apart: ``excitation`` [V] in open loop, ``r`` [m] in closed loop (the other one is NaN).

    The controller runs at ``fs`` [Hz] (1-100 kHz) with zero-order hold; the plant is integrated by
    RK4 with ``substeps`` steps per period (default 10). The run starts at rest (x = v = z = 0,
    u = u0 = u_min) unless ``x0`` (n_ax, 9) is given (the states of a switched-off realism item are
    held where ``x0`` puts them; a switched-off mode starts with zero velocity); ``seed`` fixes the sensor noise.
    ``progress``, if given, is called with the completed fraction (the run is then split in chunks).
    ``feedforward``: a learned :class:`~piezostage.learning.Feedforward` (or a per-axis dict of them)
    added, periodically from t = 0, to the reference (``adds_to="reference"``, m) or to the
    controller's output (``adds_to="u"``, V, before the supervisor) (closed loop only).

    ``duration``: simulated time [s].
    """
    stage = _as_stage(plant)
    fs, substeps, dt, n_steps = _timing(duration, fs, substeps)
    seed = integer("seed", seed, low=0)
    axes = _axes(axis)
    n_ax = len(axes)

    if (controller is None) == (excitation is None):
        raise ParameterError("give either excitation= (open loop) or controller= with reference= (closed loop)")
    closed = controller is not None
    if closed:
        if reference is None:
            raise ParameterError("closed loop needs reference= (a Signal in m, or per-sample values)")
        ctrls = _per_axis("controller", controller, axes)
        _check_controllers(ctrls, dt, "axes")
        refs = _per_axis("reference", reference, axes)
    else:
        ctrls = [OpenLoop(dt) for _ in axes]
        refs = _per_axis("excitation", excitation, axes)

    true = {a: stage.true_params(a) for a in axes}
    P = pack_plants([true[a] for a in axes], stage.realism)
    check_rate(fs, substeps, P)
    R = np.ascontiguousarray(np.stack([_sample("reference" if closed else "excitation", s, n_steps, dt,
                                               value_only=not closed) for s in refs], axis=1))
    if feedforward is not None:
        if not closed:
            raise ParameterError("feedforward= applies to a closed loop (controller= and reference=)")
        ffs = _per_axis("feedforward", feedforward, axes)
        for ff in ffs:
            if ff is not None and not hasattr(ff, "samples"):
                raise ParameterError(f"feedforward must be a piezostage.learning.Feedforward, got {type(ff).__name__}")
        if any(ff is not None and ff.adds_to == "u" for ff in ffs):
            R = np.ascontiguousarray(np.concatenate([R, np.zeros(R.shape[:2] + (1,))], axis=2))
        for i, ff in enumerate(ffs):
            if ff is not None:
                if ff.adds_to == "u":
                    R[:, i, 3] += ff.samples(n_steps, dt)[:, 0]
                else:
                    R[:, i, :3] += ff.samples(n_steps, dt)
    Kf = coupling_gains(stage, axes, true)
    if stage.realism.noise_rms > 0:
        noise = np.random.default_rng(seed).standard_normal((n_steps, n_ax)) * stage.realism.noise_rms
    else:
        noise = np.zeros((n_steps, n_ax))
    if external_force is None:
        dext = np.zeros((n_steps, n_ax))
    else:
        dext = np.asarray(external_force, dtype=float)
        if dext.shape == (n_steps,) and n_ax == 1:
            dext = dext[:, None]
        if dext.shape != (n_steps, n_ax) or not np.all(np.isfinite(dext)):
            raise ParameterError(f"external_force must be a finite ({n_steps}, {n_ax}) array [N], got shape {dext.shape}")
        dext = np.ascontiguousarray(dext)
    u_init = np.array([true[a].u_min if u0 is None else real("u0", u0) for a in axes])
    X = initial_state(P, u_init, x0)

    for c in ctrls:
        c.reset()
    bundles = [c.kernel for c in ctrls]
    step, loop = _loop_for(bundles[0].step, _kernels.closed_loop, _kernels.closed_loop_custom)
    C = _stack_padded([b.params for b in bundles])
    S = _stack_padded([b.state0 for b in bundles])
    Q, W = _supervisors(ctrls)
    G, M = _repetitive_rows(ctrls)
    mon_names = tuple(bundles[0].monitors)
    mon_idx = np.array([bundles[0].monitors[n] for n in mon_names], dtype=np.int64)

    out_y = np.empty((n_steps, n_ax))
    out_u = np.empty((n_steps, n_ax))
    out_x = np.empty((n_steps, n_ax, N_PLANT_X))
    out_mon = np.empty((n_steps, n_ax, len(mon_names)))
    ua = u_init.copy()
    buf = input_state(P, u_init)
    n_chunks = 1 if progress is None else max(1, min(100, n_steps // 2000))
    bounds = np.linspace(0, n_steps, n_chunks + 1).astype(np.int64)
    status = _kernels.OK
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        status, k_fail = loop(step, C, S, Q, W, G, M, P, Kf, R[lo:hi], noise[lo:hi], dext[lo:hi], ua, buf, X, lo,
                                              dt, substeps, X_LIMIT, out_y[lo:hi], out_u[lo:hi], out_x[lo:hi],
                                              mon_idx, out_mon[lo:hi])
        if status != _kernels.OK:
            break
        if progress is not None:
            progress(hi / n_steps)
    if status != _kernels.OK:
        raise SimulationError(f"simulation failed at step {k_fail} (t = {k_fail * dt:.6g} s): {_kernels.STATUS_TEXT[status]}")
    for c, srow, wrow, mrow in zip(ctrls, S, W, M):
        c._load_state(srow, wrow, mrow)  # leave the Python-side controller in its final state
    t = np.arange(n_steps) * dt
    xt = out_x[:, :, 0] + out_x[:, :, 3] + out_x[:, :, 7] + out_x[:, :, 8]
    value = R[:, :, 0].copy()  # the reference [m] in closed loop, the excitation [V] in open loop: two fields
    nan = np.full_like(value, np.nan)
    return SimulationResult(
        t=t, r=value if closed else nan, excitation=nan if closed else value, y=out_y, u=out_u, x=xt, state=out_x,
        state_names=STATE_NAMES, axes=axes,        fs=fs, substeps=substeps, closed_loop=closed,
        monitors={n: out_mon[:, :, j].copy() for j, n in enumerate(mon_names)},
        trip=np.array([status_of(w) for w in W], dtype=np.int64).reshape(n_ax, 2),
        meta={"seed": seed, "stage": stage.name, "ideal": stage.realism.is_ideal,
              "controller": ctrls[0].kind, "duration_s": n_steps * dt},
    )


def _auto_chunk(n_b: int) -> int:
    """lanes per thread task: multiples of ``_kernels.LANE_STEP`` (a block runs its used lanes in those
    steps), at most 2 whole vector blocks (``_kernels.LANES``; the threads take the tasks one at a time, so
    that a thread slowed down by another process leaves the rest to the others), fewer tasks than threads
    only when there are fewer steps of lanes"""
    import numba

    w = _kernels.LANE_STEP
    per = -(-n_b // max(1, numba.get_num_threads()))
    return int(min(2 * _kernels.LANES, max(w, -(-per // w) * w)))


#: steps per time block of a metrics-only batch: about 2**21 noise samples in memory at a time
_BLOCK_SAMPLES = 1 << 21
#: noise samples per block from which a batch draws them in several threads
_THREADED_NOISE = 1 << 16


def _draw_noise(rngs, drawn, noise, n, rms, threads) -> None:
    """noise[:n] = the next n samples [m] of each draw's stream (column b: ``rngs[b]``): each stream drawn into
    its row of ``drawn`` (contiguous), then scaled by ``rms`` [m] and transposed into its column; the draws
    split over ``threads`` threads (numpy lets go of the GIL while it fills and multiplies): the same values
    as in one thread, whatever the split"""
    n_b = len(rngs)

    def part(lo, hi):
        for b in range(lo, hi):
            rngs[b].standard_normal(out=drawn[b, :n])
        np.multiply(drawn[lo:hi, :n].T, rms, out=noise[:n, lo:hi])

    k = min(threads, n_b)
    if k < 2 or n * n_b < _THREADED_NOISE:
        part(0, n_b)
        return
    from concurrent.futures import ThreadPoolExecutor

    cuts = [round(i * n_b / k) for i in range(k + 1)]
    with ThreadPoolExecutor(k) as pool:
        for job in [pool.submit(part, lo, hi) for lo, hi in zip(cuts[:-1], cuts[1:])]:
            job.result()


def simulate_batch(plants, controllers, *, reference, duration: float, fs: float = DEFAULT_FS,
                   substeps: int | None = None, realism: Realism | None = None, seed: int = 0,
                   chunk: int | None = None, raise_on_failure: bool = True, first_draw: int = 0,
                   record: str = "trajectories", window: float | None = None, sat_tol: float = 1e-4) -> BatchResult:
    """Batched single-axis closed loop over many plant parameter draws (time-major, draws innermost,
    the plant vectorised across draws; threads over chunks of ``chunk`` draws, default automatic).

    ``plants``: sequence of true :class:`StageParams` (one per draw); ``controllers``: one controller
    per draw (same type) or a single controller used for all draws. The realism items (default:
    ideal) are shared; cross-coupling is not modelled in the batched form. Noise draw b uses the
    generator seeded with ``(seed, first_draw + b)``, so each draw is reproducible on its own (and a
    batch that holds draws ``first_draw ..`` of a larger study gets the same noise as the whole study).
    Each draw's trajectory is bitwise the one :func:`simulate` computes for it with that noise.

    ``record="trajectories"`` (default) stores x and u, (n_steps, n_draws) each; ``record="metrics"``
    stores no trajectory: the run is streamed in time blocks (memory independent of the duration) and
    ``BatchResult.metrics`` holds per draw, over the samples t >= ``window`` [s] (default: the last
    half): ``e_rms`` and ``e_max`` [m] of x - r, ``sat_frac`` (share of samples with u within
    ``sat_tol`` [V] of a limit) and ``du_std`` [V] (std of the voltage increments). e_rms, e_max and
    sat_frac equal the numpy values from the trajectories bit for bit (``sqrt(mean(e * e))``: the sum
    streamed in numpy's pairwise order), du_std to a few ulp (Welford's one-pass update: numpy's std
    takes two passes; relative difference < 1e-12, tests/simulation/test_batch_soa.py).

    ``reference``: the reference Signal [m]; ``fs`` [Hz] and ``substeps`` (RK4 steps per period, default the
    simulator's) of the loop; ``raise_on_failure``: raise on a diverged draw (False: its status says so).
    """
    plants = list(plants)
    if not plants or not all(isinstance(p, StageParams) for p in plants):
        raise ParameterError("plants must be a non-empty sequence of StageParams")
    n_b = len(plants)
    realism = Realism.ideal() if realism is None else realism
    fs, substeps, dt, n_steps = _timing(duration, fs, substeps)
    chunk = _auto_chunk(n_b) if chunk is None else integer("chunk", chunk, low=1)
    first_draw = integer("first_draw", first_draw, low=0)
    if record not in ("trajectories", "metrics"):
        raise ParameterError(f"record must be 'trajectories' or 'metrics', got {record!r}")
    metrics = record == "metrics"
    if window is None:
        w0 = n_steps // 2
    else:
        w0 = int(math.ceil(real("window", window, nonnegative=True) * fs - 1e-9))
        if w0 > n_steps - 2:
            raise ParameterError(f"window={window!r} s leaves fewer than 2 samples of the {n_steps * dt:g} s run")
    sat_tol = real("sat_tol", sat_tol, nonnegative=True)
    ctrls = list(controllers) if isinstance(controllers, (list, tuple)) else [controllers] * n_b
    if len(ctrls) != n_b:
        raise ParameterError(f"got {len(ctrls)} controllers for {n_b} plants")
    _check_controllers(ctrls, dt, "draws")
    rows = pack_plants(plants, realism)
    check_rate(fs, substeps, rows)
    P = np.ascontiguousarray(rows.T)
    R = np.ascontiguousarray(_sample("reference", reference, n_steps, dt))
    # the draws' noise generators (none without noise)
    rngs = [np.random.default_rng([seed, first_draw + b]) for b in range(n_b)] if realism.noise_rms > 0 else []
    u_init = np.array([p.u_min for p in plants])
    X = np.zeros((N_PLANT_X, n_b))
    X[SUA] = u_init
    ua = u_init.copy()
    buf = input_state(P.T, u_init)
    C, S = _rows(ctrls, lambda c: (c.kernel.params, c.kernel.state0))
    Q, W = _supervisors(ctrls)
    G, M = _repetitive_rows(ctrls)
    status = np.zeros((2, n_b), dtype=np.int64)
    status[1] = n_steps
    # the metrics' sum of e^2 in numpy's pairwise order (no plan: no metrics)
    plan = _kernels.pairwise_plan(w0, n_steps - w0) if metrics else np.zeros((0, 4), dtype=np.int64)
    acc = np.zeros((_kernels.N_ACC + _kernels.n_stack_rows(plan), n_b))
    step, loop = _loop_for(ctrls[0].kernel.step, _kernels.closed_loop_batch, _kernels.closed_loop_batch_custom)
    if metrics:
        out_x = out_u = np.empty((0, n_b))
        block = max(1, min(n_steps, _BLOCK_SAMPLES // n_b))
    else:
        out_x = np.empty((n_steps, n_b))
        out_u = np.empty((n_steps, n_b))
        block = n_steps
    # no noise: no rows (the loop then adds 0.0, as the scalar path adds its zero noise); the draws' streams
    # are drawn into rows of their own (contiguous), then scaled and transposed into the loop's (steps, draws)
    noise = np.empty((block if rngs else 0, n_b))
    drawn = np.empty((n_b, block)) if rngs else None
    import numba

    for lo in range(0, n_steps, block):
        hi = min(n_steps, lo + block)
        if rngs:
            # drawn block by block: the same stream as one draw of n_steps samples
            _draw_noise(rngs, drawn, noise, hi - lo, realism.noise_rms, numba.get_num_threads())
        ox, ou = (out_x, out_u) if metrics else (out_x[lo:hi], out_u[lo:hi])
        # the threads take the chunks one at a time (dynamic schedule: a thread that another process slows
        # down leaves the remaining chunks to the others)
        schedule = numba.set_parallel_chunksize(1)
        try:
            loop(step, C, S, Q, W, G, M, P, R[lo:hi], noise[: hi - lo] if rngs else noise, ua, buf, X, lo, dt, substeps,
                 X_LIMIT, chunk, ox, ou, status, w0 if metrics else -1, sat_tol, acc, plan)
        finally:
            numba.set_parallel_chunksize(schedule)
        if np.all(status[0] != _kernels.OK):
            break
    if raise_on_failure and np.any(status[0] != _kernels.OK):
        b = int(np.flatnonzero(status[0] != _kernels.OK)[0])
        raise SimulationError(f"batch draw {b} failed at step {status[1, b]}: {_kernels.STATUS_TEXT[int(status[0, b])]}")
    trip = np.array([status_of(w) for w in W], dtype=np.int64).reshape(n_b, 2).T.copy()
    mets = None
    if metrics:
        n = acc[_kernels.A_N]
        ok = status[0] == _kernels.OK
        with np.errstate(invalid="ignore", divide="ignore"):
            mets = {"e_rms": np.sqrt(acc[_kernels.N_ACC] / n),
                    "e_max": acc[_kernels.A_EMAX].copy(), "sat_frac": acc[_kernels.A_NSAT] / n,
                    "du_std": np.sqrt(acc[_kernels.A_DM2] / (n - 1))}
        for v in mets.values():
            v[~ok] = np.nan
    return BatchResult(t=np.arange(n_steps) * dt, r=R[:, 0].copy(), x=out_x, u=out_u, status=status, fs=fs,
                       substeps=substeps, trip=trip, metrics=mets)
