"""Repetitive control (issue 12 item 3): the must-show figures, on the full twin at 20 kHz.

    python benchmarks/bench_repetitive.py            # about a minute alone
    python benchmarks/bench_repetitive.py --periods 40

Every number printed is computed here. The multi-frequency reference (period 0.25 s = 5000 samples)
from rest, no trials: the default AISMC (``design_aismc(twin, fs=20e3)``) and PID (METHOD B1, kd = 0,
no notch) without and with the repetitive stage (``with_repetitive(..., period=0.25,
sensor_bandwidth=10e3)``: gain 0.5, Q 500 Hz, lead 12 samples, the twin's known 10 kHz sensor lag;
one setting for both), RMS of the true displacement's error (and of the reading's) per period, per
mille of the reference's range. Then the longest run's growth (the largest error of a period over
the best before it, from period 10 on), the model's convergence figure rho of the linearised loop
(``ps.learning.repetitive_rho``; the lead that minimises it, ``design_repetitive``), and the exported
C of the AISMC + stage run on that closed loop's readings: bit-identical outputs and state (needs a
C compiler).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

import piezostage as ps

FS = 20e3
PERIOD = 0.25


def per_period(res, n):
    """(true, reading) RMS per period [per mille of the range]"""
    k = res.n_steps // n
    r = res.r[: k * n, 0]
    span = np.ptp(r[:n])
    e = (res.x[: k * n, 0] - r).reshape(k, n)
    m = (res.y[: k * n, 0] - r).reshape(k, n)
    return 1e3 * np.sqrt(np.mean(e ** 2, axis=1)) / span, 1e3 * np.sqrt(np.mean(m ** 2, axis=1)) / span


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--periods", type=int, default=20, help="periods of the multi reference per run (default 20)")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    twin = ps.digital_twin()
    multi = ps.multi_reference()
    n = int(round(PERIOD * FS))
    designs = {"aismc": ps.design_aismc(twin, fs=FS), "pid": ps.design_pid(twin, fs=FS, kd=0.0, notch=False)}
    show = [p for p in (1, 2, 3, 5, 10, args.periods) if p <= args.periods]
    print(f"multi-frequency reference, full twin, {FS / 1e3:g} kHz, {args.periods} periods of {PERIOD} s from rest; "
          f"true (reading) RMS per mille in periods {', '.join(map(str, show))}")
    kept = {}
    for kind, gains in designs.items():
        fam = ps.controllers.family_of(gains)
        base = ps.simulate(twin, controller=fam.make(gains), reference=multi, duration=args.periods * PERIOD, fs=FS)
        ctrl = ps.with_repetitive(gains, PERIOD, sensor_bandwidth=10e3)
        t0 = time.perf_counter()
        res = ps.simulate(twin, controller=ctrl, reference=multi, duration=args.periods * PERIOD, fs=FS)
        dt = time.perf_counter() - t0
        (e0, m0), (e, m) = per_period(base, n), per_period(res, n)
        growth = max(e[j] / e[:j].min() for j in range(10, len(e))) if len(e) > 10 else float("nan")
        print(f"  {kind:5s} without: " + " ".join(f"{e0[p - 1]:.3f} ({m0[p - 1]:.3f})" for p in show))
        print(f"  {kind:5s} with RC: " + " ".join(f"{e[p - 1]:.3f} ({m[p - 1]:.3f})" for p in show)
              + f"   [{e0[-1] / e[-1]:.0f}x lower in the last period; <= 0.3 from period {_first_below(e, 0.3)}; "
              f"largest error over the best before it (periods 10-{len(e)}): {growth:.3f}; run {dt:.2f} s]")
        T = ps.learning.repetitive_response(fam.make(gains), twin)
        best, rho_best = ps.learning.design_repetitive(fam.make(gains), twin, PERIOD, sensor_bandwidth=10e3)
        rho = {lead: ps.learning.repetitive_rho(ps.RepetitiveParams(period=PERIOD, lead=lead), T, FS)
               for lead in (12, 30)}
        print(f"  {kind:5s} model (linearised loop): rho = {rho[12]:.3f} at lead 12, {rho[30]:.3f} at lead 30; "
              f"smallest {rho_best:.3f} at lead {best.lead} (< 1: converges)")
        kept[kind] = (ctrl, res)
    print(f"  target: AISMC with RC <= 0.3 per mille true RMS without trials (AISMC alone about 0.56-0.6)")

    ctrl, res = kept["aismc"]
    try:
        from piezostage.deploy import load_c
        from piezostage.deploy.c_build import find_compiler
    except ImportError:  # pragma: no cover
        return
    if find_compiler() is None:
        print("C export: no C compiler, skipped")
    else:
        R = multi.sample(res.n_steps, 1 / FS)
        with tempfile.TemporaryDirectory() as tmp:
            c = load_c(ctrl, "rc", build_dir=tmp)
            ctrl.reset()
            t0 = time.perf_counter()
            u = np.array([ctrl.step(res.y[k, 0], R[k, 0], R[k, 1], R[k, 2]) for k in range(res.n_steps)])
            t_py = time.perf_counter() - t0
            c.reset()
            t0 = time.perf_counter()
            uc, _ = c.run(res.y[:, 0], R[:, 0], R[:, 1], R[:, 2], monitors=False)
            t_c = time.perf_counter() - t0
            plain = load_c(ps.with_repetitive(ctrl, PERIOD).gains, "plain", build_dir=tmp)  # the anchor: no stage
            t0 = time.perf_counter()
            plain.run(res.y[:, 0], R[:, 0], R[:, 1], R[:, 2], monitors=False)
            t_plain = time.perf_counter() - t0
            same = bool(np.array_equal(uc, u) and np.array_equal(c.repetitive_state, ctrl._m)
                        and np.array_equal(c.state, ctrl.state))
            print(f"C export of AISMC + RC on the run's {res.n_steps} readings: bit-identical outputs and state: "
                  f"{same} "
                  f"(max |du| {np.max(np.abs(uc - u)):.3g} V; C state {c.repetitive_state.shape[0] + c.state.shape[0]} "
                  f"doubles); C step {t_c / res.n_steps * 1e9:.0f} ns, {t_c / t_plain:.1f}x the C step without the "
                  f"stage; "
                  f"Python step() {t_py / t_c:.0f}x slower than the C")
    print(f"total {time.perf_counter() - t_all:.0f} s")


def _first_below(e, level):
    k = np.flatnonzero(e <= level)
    return int(k[0]) + 1 if k.size else None


if __name__ == "__main__":
    main()
