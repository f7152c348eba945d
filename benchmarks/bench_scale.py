"""Draws per second of the Monte Carlo study (piezostage.scale.monte_carlo) against its anchor, side by side.

The same N true plants (relative spreads m 10 %, k 10 %, T 5 % uniform, beta0 20 %, sigma1 20 %,
psi3 20 % around the twin's X axis) run the AISMC designed for the nominal model at 20 kHz
(10 RK4 substeps, one-sample delay, amplifier/sensor lags, second mode, quantisation; noise off so
that every path computes the same trajectory), tracking the multi-frequency reference for 0.2 s:

  1. anchor: a plain Python loop of piezostage.simulate() over the draws' plants, metrics in numpy
  2. monte_carlo(backend="local")              (simulate_batch in this process, numba threads)
  3. monte_carlo(backend="local", workers=2)   (a pool of 2 spawned processes)
  4. monte_carlo on a dask.distributed LocalCluster of 2 worker processes (1 thread each)

Every path's e_rms / e_max per draw is checked against the anchor's before its speed is reported.
Warm-up runs (compilation, worker start-up) are excluded; the pool and the cluster are started
once and timed on a second study. The first study on the fresh cluster is timed and printed on its
own: it is what loading the cached compiled loop costs a new worker.

    python benchmarks/bench_scale.py [--draws N]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

import piezostage as ps
from piezostage.scale import Uncertainty, monte_carlo

FS = 20e3
DURATION = 0.2
SPREAD = "m=0.1,k=0.1,T=0.05:uniform,beta0=0.2,sigma1=0.2,psi3=0.2"


def anchor(ctrl, unc, stage, realism, draws, seed):
    """the plain loop: one simulate() per draw, the metrics over the last half in numpy"""
    nom = stage.nominal_params("x")
    out = np.empty((draws, 2))
    for b in range(draws):
        p = unc.draw(nom, seed, b)
        res = ps.simulate(ps.Stage(x=p, y=p, z=p, realism=realism), controller=ctrl, reference=ps.multi_reference(),
                          duration=DURATION, fs=FS)
        w = res.t >= DURATION / 2 - 1e-12
        e = res.x[w, 0] - res.r[w, 0]
        span = np.ptp(res.r[w, 0])
        out[b] = (np.sqrt(np.mean(e * e)) / span * 1e3, np.max(np.abs(e)) / span * 1e3)
    return out


def agree(res, ref) -> float:
    got = np.column_stack([res.metrics["e_rms_permille"], res.metrics["e_max_permille"]])
    return float(np.max(np.abs(got - ref) / np.abs(ref)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=512)
    args = ap.parse_args(argv)
    n = args.draws
    stage = ps.digital_twin()
    realism = stage.realism.replace(noise_rms=0.0, mismatch=None)
    ctrl = ps.AISMC(ps.design_aismc(stage, fs=FS))
    unc = Uncertainty.parse(SPREAD)
    common = dict(reference=ps.multi_reference(), duration=DURATION, plant=stage, realism=realism, seed=0)
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; {n} draws of {DURATION} s at "
          f"{FS / 1e3:g} kHz, {SPREAD}")

    monte_carlo(ctrl, unc, draws=2, **common)                     # compile / load caches
    anchor(ctrl, unc, stage, realism, 2, 0)
    t = time.perf_counter()
    ref = anchor(ctrl, unc, stage, realism, n, 0)
    t_anchor = time.perf_counter() - t
    rows = [("python loop of simulate() (anchor)", t_anchor, 0.0)]

    t = time.perf_counter()
    res = monte_carlo(ctrl, unc, draws=n, chunk_draws=32, **common)
    rows.append(("monte_carlo local (numba threads)", time.perf_counter() - t, agree(res, ref)))

    monte_carlo(ctrl, unc, draws=4, chunk_draws=2, workers=2, **common)   # pool start-up, measured below
    t = time.perf_counter()
    res = monte_carlo(ctrl, unc, draws=n, chunk_draws=max(1, n // 4), workers=2, **common)
    rows.append(("monte_carlo local, 2 processes (incl. start)", time.perf_counter() - t, agree(res, ref)))

    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        t = time.perf_counter()
        monte_carlo(ctrl, unc, draws=4, chunk_draws=2, backend=client, threads=1, **common)   # warm the workers
        cold = time.perf_counter() - t
        t = time.perf_counter()
        res = monte_carlo(ctrl, unc, draws=n, chunk_draws=max(1, n // 8), backend=client, threads=1, **common)
        rows.append(("monte_carlo dask LocalCluster 2 workers", time.perf_counter() - t, agree(res, ref)))

    print(f"{'path':<48}{'time [s]':>10}{'draws/s':>10}{'vs anchor':>11}{'max rel. diff':>15}")
    for name, dt, diff in rows:
        print(f"{name:<48}{dt:>10.3f}{n / dt:>10.1f}{t_anchor / dt:>10.2f}x{diff:>15.2e}")
    print(f"first 4-draw study on the fresh cluster (workers started, their compiled loops not yet loaded): "
          f"{cold:.2f} s")
    worst = max(d for _, _, d in rows)
    assert worst < 1e-9, f"a path disagrees with the anchor by {worst:.3g} (relative)"
    print("all paths agree with the anchor (max relative difference of e_rms/e_max < 1e-9)")


if __name__ == "__main__":
    main()
