"""Deployment benchmarks: the exported C step vs the numba kernel, and the pacing of the Python loop.

    python benchmarks/bench_deploy.py                 # both parts (about half a minute)
    python benchmarks/bench_deploy.py --no-pacing
    python benchmarks/bench_deploy.py --seconds 5     # longer paced runs

Part 1: the cost of one controller step (AISMC lqr / fixed-time, PID, SMC, SMC-PI designed for the
twin at 10 kHz) over the same 10^6 inputs (y of a closed-loop twin run, tiled; reference with
derivatives):
  * C: the exported code compiled with -O2 -std=c99 -ffp-contract=off, run in a C loop (one ctypes call);
  * numba: the same kernel in a compiled loop (``step_builtin``, as inside the simulator's fused loop);
  * Python: ``controller.step()`` per sample (numba dispatch + float conversions), and the ctypes
    ``CController.step()`` per sample for comparison.
Part 2: ``RealTimeLoop`` paced against ``time.perf_counter`` with ``TwinInterface`` at 1, 2, 5 and
10 kHz (AISMC designed at each rate), with the default scheduler (also with a recording checkpointed every 0.5 s) and, where permitted,
under SCHED_FIFO (``RealTimeLoop(priority=50)``): overruns, lateness and computation-time percentiles, and the
lockstep throughput (the rate the Python loop reaches with no pacing at all). The machine's load
average is printed: pacing numbers are only meaningful beside it.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numba as nb
import numpy as np

import piezostage as ps
from piezostage.controllers._dispatch import step_builtin
from piezostage.controllers.registry import builtin_kind
from piezostage.controllers.serialization import controller_from_gains
from piezostage.deploy import RealTimeLoop, TwinInterface, find_compiler, load_c

N_STEPS = 1_000_000


# not cached on purpose: numba keys a cache entry on this file only, and the loop inlines the package's
# kernels, so a cached copy would time stale kernels after a change under controllers/ (the package's
# own caches are guarded by piezostage._jitcache; this file is not)
@nb.njit(cache=False)
def _kernel_loop(kind, p, s, y, r, rd, rdd, u):
    for k in range(y.shape[0]):
        u[k] = step_builtin(kind, p, s, y[k], r[k], rd[k], rdd[k])


def _designs(twin, fs):
    return {"aismc lqr": ps.design_aismc(twin, fs=fs), "aismc fixed-time": ps.design_aismc(twin, fs=fs, mode="fixed-time"),
            "pid": ps.design_pid(twin, fs=fs), "smc": ps.design_smc(twin, fs=fs), "smc-pi": ps.design_smc_pi(twin, fs=fs)}


def _best(fn, repeat=3):
    """best wall time of ``repeat`` calls [s]"""
    return min(timeit.repeat(fn, number=1, repeat=repeat))


def step_costs(fs=10_000.0):
    twin = ps.digital_twin()
    ref = ps.sine_reference(50.0)
    print(f"\n## Controller step cost ({N_STEPS:,} steps, fs = {fs:g} Hz designs, best of 3)\n")
    print("| controller | C export [ns] | numba kernel in a compiled loop [ns] | C / numba | controller.step() from Python [ns]"
          " | ctypes CController.step() [ns] | Python / C |")
    print("|---|---|---|---|---|---|---|")
    for name, gains in _designs(twin, fs).items():
        ctrl = controller_from_gains(gains)
        sim = ps.simulate(twin, duration=0.5, fs=fs, controller=ctrl, reference=ref)
        y = np.ascontiguousarray(np.resize(sim.y[:, 0], N_STEPS))
        R = np.resize(ref.sample(sim.y.shape[0], 1.0 / fs), (N_STEPS, 3))
        r, rd, rdd = (np.ascontiguousarray(R[:, j]) for j in range(3))
        c = load_c(gains, "bench")
        u_c = np.empty(N_STEPS)

        def run_c():
            c.reset()
            u_c[:] = c.run(y, r, rd, rdd, monitors=False)[0]

        t_c = _best(run_c) / N_STEPS
        kind = builtin_kind(ctrl.kernel.step)
        p = np.array(ctrl.kernel.params)
        u_n = np.empty(N_STEPS)
        _kernel_loop(kind, p, np.array(ctrl.kernel.state0), y[:10], r[:10], rd[:10], rdd[:10], u_n[:10])

        def run_numba():
            _kernel_loop(kind, p, np.array(ctrl.kernel.state0), y, r, rd, rdd, u_n)

        t_n = _best(run_numba) / N_STEPS
        assert np.max(np.abs(u_n - u_c)) <= 1e-12, "C and numba disagree"
        n_py = 100_000
        yl, rl, rdl, rddl = y[:n_py].tolist(), r[:n_py].tolist(), rd[:n_py].tolist(), rdd[:n_py].tolist()

        def run_py(step):
            def go():
                for k in range(n_py):
                    step(yl[k], rl[k], rdl[k], rddl[k])
            return go

        ctrl.reset()
        t_py = _best(run_py(ctrl.step)) / n_py
        t_cpy = _best(run_py(c.step)) / n_py
        print(f"| {name} | {t_c * 1e9:.0f} | {t_n * 1e9:.0f} | {t_c / t_n:.2f} | {t_py * 1e9:.0f} | {t_cpy * 1e9:.0f} | "
              f"{t_py / t_c:.0f}x |")


def pacing(seconds=2.0):
    twin = ps.digital_twin()
    ref = ps.sine_reference(5.0)
    load = os.getloadavg()
    print(f"\n## Python real-time loop against the twin ({seconds:g} s per rate; load average {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs)\n")
    fifo = hasattr(os, "sched_setscheduler")
    if fifo:
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            os.sched_setscheduler(0, *old)
        except OSError:
            fifo = False
    print("AISMC needs fs >= ~8 kHz on the twin (design_aismc refuses lower rates); below that the loop runs the PID "
          "baseline, a sensible controller at those rates\n")
    print("| fs [Hz] | controller | scheduler | periods | overruns | overrun % | lateness p50 / p90 / p99 / p99.9 / max [us] | "
          "compute p50 / p99 / max [us] | lockstep throughput [periods/s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for fs in (1000.0, 2000.0, 5000.0, 10000.0):
        ctrl = ps.AISMC(ps.design_aismc(twin, fs=fs)) if fs >= 8000.0 else ps.PID(ps.design_pid(twin, fs=fs))
        iface = TwinInterface(twin, fs=fs)
        t0 = time.perf_counter()
        lock = RealTimeLoop(ctrl, iface, ref, fs, seconds, realtime=False).run()
        throughput = lock.n_steps / (time.perf_counter() - t0)
        runs = [("default", {}), ("default + checkpoints every 0.5 s", {"checkpoint": True})]
        if fifo:
            runs.append(("SCHED_FIFO 50", {"priority": 50}))
        for label, kw in runs:
            with tempfile.TemporaryDirectory() as tmp:
                rec = dict(recording=Path(tmp) / "r.npz", checkpoint_every=0.5) if kw.pop("checkpoint", False) else {}
                res = RealTimeLoop(ctrl, iface, ref, fs, seconds, **kw, **rec).run()
            st = res.pacing()
            lat = " / ".join(f"{st[f'lateness_{q}_us']:.1f}" for q in ("p50", "p90", "p99", "p99.9", "max"))
            cmp_ = " / ".join(f"{st[f'compute_{q}_us']:.1f}" for q in ("p50", "p99", "max"))
            print(f"| {fs:g} | {ctrl.kind} | {label} | {res.n_steps} | {res.overruns} | "
                  f"{100 * st['overrun_fraction']:.2f} | {lat} | {cmp_} | {throughput:,.0f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-steps", action="store_true", help="skip the step-cost table")
    ap.add_argument("--no-pacing", action="store_true", help="skip the pacing table")
    ap.add_argument("--seconds", type=float, default=2.0, help="length of each paced run [s]")
    args = ap.parse_args(argv)
    print(f"piezostage {ps.__version__}, numba {nb.__version__}, Python {sys.version.split()[0]}, C compiler "
          f"{find_compiler()}")
    if not args.no_steps:
        if find_compiler() is None:
            print("no C compiler on PATH: skipping the step-cost table")
        else:
            step_costs()
    if not args.no_pacing:
        pacing(args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
