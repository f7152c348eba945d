"""Plant-seconds per wall-second of the batched closed loop against its anchors, side by side (issue 16).

The same N draws (relative spreads m 10 %, k 10 %, T 5 % uniform, beta0 20 %, sigma1 20 %, psi3 20 %
around the twin's X axis) run the AISMC designed for the nominal twin at 20 kHz, 10 RK4 substeps,
the twin's full realism (delay, amplifier/sensor lags, second mode, creep, DAC/ADC quantisation,
slew, payload/contact/play as configured; noise off so that every path computes the same
trajectory), tracking the multi-frequency reference:

  1. a plain Python loop of piezostage.simulate() over the draws (the scalar path)
  2. the previous batched path: the per-draw loop of simulate_batch before issue 16 (threads over
     chunks of draws, each draw's RK4 substeps in turn; copied below as it was)
  3. simulate_batch (time-major SoA, the plant vectorised across draws, threads over chunks)

Per-draw metrics (e_rms, e_max over the last half) are compared bitwise with the loop's, those of the
trajectories and those the metrics-only mode (``record="metrics"``, no trajectory: the sums streamed in
numpy's pairwise order) computes; then bench_simulation.py's batched
comparison (simulate_batch against its hand-fused SoA anchor, PID+FF at 10 kHz) in the same run. ``--memory``: a metrics-only
10 000 x 1 s Monte Carlo in a child process, its peak RSS (ru_maxrss).

    python benchmarks/bench_batch.py [--draws 256] [--duration 0.2] [--memory]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import time

from piezostage._threads import default_blas_env  # imports no numpy

# one BLAS thread, as the CLI sets it (before numpy loads): no BLAS worker spinning beside numba's threads
# after the design's linear algebra (it took ~9 % of the CPU samples of a batch run)
default_blas_env()

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

import piezostage as ps  # noqa: E402
from piezostage.controllers.registry import builtin_kind  # noqa: E402
from piezostage.controllers.supervisor import supervise, watched_value  # noqa: E402
from piezostage.models._kernels import (N_INPUT_S, N_PLANT_X, P_ADC_LSB, SC1, SC2, SQ, SUA, SX, input_hysteresis, pack_plant,  # noqa: E402
                                        quantize, rk4_axis, sensor_out)
from piezostage.scale import Uncertainty  # noqa: E402
from piezostage.simulation import _kernels as K  # noqa: E402
from piezostage.simulation._kernels import _invoke  # noqa: E402
from piezostage.simulation.engine import _stack_padded, _supervisors  # noqa: E402

FS = 20e3
SPREAD = "m=0.1,k=0.1,T=0.05:uniform,beta0=0.2,sigma1=0.2,psi3=0.2"


# ---------------------------------------------------------------------------------------------
# the previous batched loop (simulation/_kernels.py before issue 16), kept as the anchor
# ---------------------------------------------------------------------------------------------
def _previous_batch(step, C, S, Q, W, P, R, noise, u0, X, dt, substeps, x_limit, chunk, out_x, out_u, status):
    """Batched single-axis loop over n_b plants (no cross-coupling), shared reference.

    Structure of arrays: P (n_p, n_b), X (N_PLANT_X, n_b), noise (n_steps, n_b), outputs
    out_x / out_u (n_steps, n_b) true displacement and held voltage. Controllers C, S and supervisors Q, W (in
    place) are (n_b, .) rows.
    Threads take chunks of ``chunk`` plants; inside a chunk the time loop is outermost and the plants
    innermost. ``status`` (2, n_b) receives (code, step) per plant.
    """
    n_steps = R.shape[0]
    n_p, n_b = P.shape
    nx = N_PLANT_X
    h = dt / substeps
    n_chunks = (n_b + chunk - 1) // chunk
    for c in nb.prange(n_chunks):
        lo = c * chunk
        hi = min(n_b, lo + chunk)
        m = hi - lo
        Pc = np.empty((m, n_p))
        Xc = np.empty((m, nx))
        for b in range(m):
            for j in range(n_p):
                Pc[b, j] = P[j, lo + b]
            for j in range(nx):
                Xc[b, j] = X[j, lo + b]
        ua = np.empty(m)
        buf = np.empty((m, N_INPUT_S))
        alive = np.ones(m, dtype=np.bool_)
        for b in range(m):
            ua[b] = u0[lo + b]
            for j in range(N_INPUT_S):
                buf[b, j] = u0[lo + b]
            status[0, lo + b] = K.OK
            status[1, lo + b] = n_steps
        for k in range(n_steps):
            for b in range(m):
                if not alive[b]:
                    out_x[k, lo + b] = np.nan
                    out_u[k, lo + b] = np.nan
                    continue
                p = Pc[b]
                s = Xc[b]
                out_x[k, lo + b] = s[SX] + s[SQ] + s[SC1] + s[SC2]
                y = quantize(sensor_out(p, s) + noise[k, lo + b], p[P_ADC_LSB])
                u = _invoke(step, C[lo + b], S[lo + b], y, R[k, 0], R[k, 1], R[k, 2])
                u = supervise(Q[lo + b], W[lo + b], y, R[k, 0], u, watched_value(Q[lo + b], S[lo + b]))
                if not math.isfinite(u):
                    status[0, lo + b] = K.NONFINITE_CONTROL
                    status[1, lo + b] = k
                    alive[b] = False
                    out_u[k, lo + b] = np.nan
                    continue
                ua[b] = K._input_chain(p, u, k, buf[b], ua[b], dt)
                out_u[k, lo + b] = ua[b]
                rk4_axis(p, s, input_hysteresis(p, ua[b], buf[b]), 0.0, h, substeps)
                bad = False
                for j in range(nx):
                    if not math.isfinite(s[j]):
                        bad = True
                if bad:
                    status[0, lo + b] = K.NONFINITE_STATE
                    status[1, lo + b] = k
                    alive[b] = False
                elif abs(s[SX]) > x_limit:
                    status[0, lo + b] = K.DIVERGED
                    status[1, lo + b] = k
                    alive[b] = False
        for b in range(m):
            for j in range(nx):
                X[j, lo + b] = Xc[b, j]
    return 0


previous_batch = nb.njit(cache=True, parallel=True)(_previous_batch)


def run_previous(plants, ctrl, R, realism, duration, chunk=16):
    """simulate_batch as it was (trajectories x, u)"""
    n_b = len(plants)
    n_steps = int(round(duration * FS))
    P = np.ascontiguousarray(np.stack([pack_plant(p, realism) for p in plants], axis=1))
    noise = np.zeros((n_steps, n_b))
    u_init = np.array([p.u_min for p in plants])
    X = np.zeros((N_PLANT_X, n_b))
    X[SUA] = u_init
    ctrls = [ctrl] * n_b
    C = _stack_padded([c.kernel.params for c in ctrls])
    S = _stack_padded([c.kernel.state0 for c in ctrls])
    Q, W = _supervisors(ctrls)
    out_x = np.empty((n_steps, n_b))
    out_u = np.empty((n_steps, n_b))
    status = np.zeros((2, n_b), dtype=np.int64)
    previous_batch(builtin_kind(ctrl.kernel.step), C, S, Q, W, P, R[:n_steps], noise, u_init, X, 1 / FS, 10,
                   0.01, chunk, out_x, out_u, status)
    return out_x, out_u


def metrics(x, r, w0):
    """(e_rms, e_max) [m] of x - r over samples w0.. (per column), as scale's metrics compute them"""
    out = np.empty((x.shape[1], 2))
    for b in range(x.shape[1]):
        e = np.ascontiguousarray(x[w0:, b]) - r[w0:]
        out[b] = math.sqrt(float(np.mean(e * e))), float(np.max(np.abs(e)))
    return out


def best_of(fn, repeat):
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def memory_child(draws: int, duration: float) -> None:
    import resource

    stage = ps.digital_twin()
    ctrl = ps.AISMC(ps.design_aismc(stage, fs=FS))
    t = time.perf_counter()
    from piezostage.scale import monte_carlo

    res = monte_carlo(ctrl, SPREAD, reference=ps.multi_reference(), duration=duration, draws=draws,
                               plant=stage, chunk_draws=256)
    dt = time.perf_counter() - t
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"MEMORY draws={draws} duration={duration} ok={int(res.ok.sum())} wall_s={dt:.1f} peak_rss_MiB={rss:.0f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=256)
    ap.add_argument("--duration", type=float, default=0.2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--anchor-plants", type=int, default=64, help="plants of bench_simulation's hand-fused SoA anchor")
    ap.add_argument("--memory", action="store_true", help="also run the 10 000 x 1 s metrics-only study")
    ap.add_argument("--memory-child", nargs=2, type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child:
        return memory_child(int(args.memory_child[0]), args.memory_child[1])
    n, dur = args.draws, args.duration
    stage = ps.digital_twin()
    realism = stage.realism.replace(noise_rms=0.0, mismatch=None)
    ctrl = ps.AISMC(ps.design_aismc(stage, fs=FS))
    nom = stage.nominal_params("x")
    unc = Uncertainty.parse(SPREAD)
    plants = [unc.draw(nom, 0, b) for b in range(n)]
    ref = ps.multi_reference()
    n_steps = int(round(dur * FS))
    R = ref.sample(n_steps, 1 / FS)
    w0 = n_steps // 2
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, numba {nb.__version__}, "
          f"{nb.get_num_threads()} threads; {n} draws x {dur} s of AISMC at {FS / 1e3:g} kHz, 10 substeps, {SPREAD}; "
          f"load average {os.getloadavg()[0]:.1f}")

    def loop():
        xs = np.empty((n_steps, n))
        for b, p in enumerate(plants):
            xs[:, b] = ps.simulate(ps.Stage(x=p, y=p, z=p, realism=realism), controller=ctrl, reference=ref,
                                   duration=dur, fs=FS).x[:, 0]
        return xs

    def batch(record="trajectories"):
        return ps.simulate_batch(plants, ctrl, reference=ref, duration=dur, fs=FS, realism=realism, record=record)

    # warm-up: compilation / cache loading
    ps.simulate(ps.Stage(x=nom, y=nom, z=nom, realism=realism), controller=ctrl, reference=ref, duration=1e-3, fs=FS)
    run_previous(plants[:2], ctrl, R, realism, 1e-3)
    ps.simulate_batch(plants[:2], ctrl, reference=ref, duration=1e-3, fs=FS, realism=realism)
    ps.simulate_batch(plants[:2], ctrl, reference=ref, duration=2e-3, fs=FS, realism=realism, record="metrics")

    # interleaved, best of --repeat each; wall time and process CPU time (all threads)
    paths = {"loop": loop, "previous": lambda: run_previous(plants, ctrl, R, realism, dur)[0],
             "soa": batch, "metrics": lambda: batch("metrics")}
    wall = dict.fromkeys(paths, math.inf)
    cpu = dict.fromkeys(paths, math.inf)
    out = {}
    for _ in range(args.repeat):
        for name, fn in paths.items():
            t, c = time.perf_counter(), time.process_time()
            out[name] = fn()
            wall[name] = min(wall[name], time.perf_counter() - t)
            cpu[name] = min(cpu[name], time.process_time() - c)
    xs_loop, xs_prev, res, met = out["loop"], out["previous"], out["soa"], out["metrics"]
    ref_m = metrics(xs_loop, R[:, 0], w0)
    same_prev = np.array_equal(metrics(xs_prev, R[:, 0], w0), ref_m)
    same_new = np.array_equal(metrics(np.asarray(res.x), R[:, 0], w0), ref_m) and np.array_equal(res.x, xs_loop)
    streamed = np.column_stack([met.metrics["e_rms"], met.metrics["e_max"]])
    same_met = np.array_equal(streamed, ref_m)
    dev = float(np.max(np.abs(streamed - ref_m) / ref_m))
    plant_s = n * dur
    print(f"{'path':<52}{'wall [s]':>9}{'plant-s/s':>11}{'vs loop':>9}{'vs previous':>13}{'CPU vs prev.':>14}"
          "  per-draw metrics")
    rows = [("loop", "Python loop of simulate() (scalar path, anchor)", "—"),
            ("previous", "previous simulate_batch (per-draw loop, threads)", "bitwise" if same_prev else "DIFFER"),
            ("soa", "simulate_batch (SoA, vectorised plant, threads)", "bitwise" if same_new else "DIFFER"),
            ("metrics", "simulate_batch record='metrics' (streamed)",
             "bitwise" if same_met else f"DIFFER (max rel. {dev:.1e})")]
    for key, name, note in rows:
        t = wall[key]
        print(f"{name:<52}{t:>9.3f}{plant_s / t:>11.1f}{wall['loop'] / t:>8.2f}x{wall['previous'] / t:>12.2f}x"
              f"{cpu['previous'] / cpu[key]:>13.2f}x  {note}")
    assert same_prev and same_new and same_met, "a batched path disagrees with the loop"
    # the hand-fused SoA anchor of bench_simulation.py, re-measured in the same run
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import bench_simulation

    thr_ps, thr_fb, err = bench_simulation.batched_comparison(args.anchor_plants, args.repeat)
    print(f"bench_simulation's batched anchor ({args.anchor_plants} plants x 1 s, PID+FF at 10 kHz): simulate_batch "
          f"{thr_ps:.1f} plant-s/s, hand-fused SoA {thr_fb:.1f} plant-s/s, ratio {thr_ps / thr_fb:.2f} (target >= 0.6); "
          f"max |dx| {err:.1e} rel; load average {os.getloadavg()[0]:.1f}")
    if args.memory:
        out = subprocess.run([sys.executable, __file__, "--memory-child", "10000", "1.0"], capture_output=True,
                             text=True, check=True)
        print(out.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
