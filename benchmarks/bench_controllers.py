"""Controller comparison on the full-realism digital twin at 20 kHz, and the cost of a controller step.

    python benchmarks/bench_controllers.py            # table + timing (about a minute)
    python benchmarks/bench_controllers.py --no-timing
    python benchmarks/bench_controllers.py --fs 10000

Part 1 (METHOD §6.1, §6.5, §6.6): AISMC (``design_aismc`` defaults), B1 PID + feedforward, B2 SMC and
B3 SMC + inverse PI (``design_pid`` / ``design_smc`` / ``design_smc_pi`` defaults; B3's inverse from a
1 Hz open-loop experiment on the twin over 10-40 um) on ``piezostage.digital_twin()`` with every
realism item (mismatch, noise, quantisation, delay, amplifier and sensor lag, second mode). X and Y
are co-simulated with their cross-coupling; Y tracks the same reference shape shifted by 90 degrees.
References: biased sines at 1, 5, 10, 20, 50 Hz and the multi-frequency reference, with the
METHOD §6.1 durations and evaluation windows. Reported: e_rms / e_max in per mille of the range of
the reference over the window, on the true X displacement; the METHOD §6.6 prototype figures (the
anchors) are printed beside them. Targets (issue 4): AISMC multi <= 1.5 per mille and >= 3x better
than each baseline; at 50 Hz <= 8 per mille and better than each baseline; no saturation; K_hat
well below K_max.

Part 2: the cost of one AISMC ``step()`` called from Python (anchor: the open-loop kernel through
the same Python call), and of one AISMC kernel step inside the compiled loop: a long simulation
with the AISMC minus the same simulation with the open-loop kernel, per step (target <= 1 us).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

import piezostage as ps
from piezostage.controllers.aismc import AISMC
from piezostage.controllers.baselines import design_pid, design_smc, design_smc_pi
from piezostage.tuning import design_aismc
from piezostage.controllers.openloop import OpenLoop
from piezostage.controllers.smc import SMC, SMCPI
from piezostage.signals import Sines

#: (name, frequency or None for multi, duration [s], window [s]) of METHOD §6.1
CASES = [("sin 1 Hz", 1.0, 1.5, 1.0), ("sin 5 Hz", 5.0, 0.5, 0.2), ("sin 10 Hz", 10.0, 0.3, 0.1),
         ("sin 20 Hz", 20.0, 0.2, 0.1), ("sin 50 Hz", 50.0, 0.2, 0.1), ("multi", None, 0.75, 0.5)]
#: METHOD §6.6 prototype e_rms / e_max [per mille] (indicative anchors, not targets to tune to)
PROTOTYPE = {
    "aismc": [(0.06, 0.20), (0.22, 0.46), (0.56, 0.94), (1.71, 2.78), (7.92, 13.5), (1.17, 2.51)],
    "pid": [(2.33, 4.04), (11.2, 17.4), (21.7, 32.9), (40.0, 58.2), (67.9, 95.2), (27.2, 53.3)],
    "smc": [(1.75, 3.15), (8.15, 12.9), (16.2, 25.4), (33.3, 51.9), (83.8, 127), (22.5, 47.9)],
    "smc-pi": [(0.46, 1.33), (2.04, 5.95), (4.00, 11.9), (6.47, 19.5), (10.1, 23.9), (4.75, 17.0)],
}
LABEL = {"aismc": "AISMC", "pid": "B1 PID+FF", "smc": "B2 SMC", "smc-pi": "B3 SMC+PI"}


def references(freq):
    """(X reference, Y reference shifted by 90 degrees) [m]"""
    if freq is not None:
        return ps.sine_reference(freq), ps.sine_reference(freq, phase=math.pi / 2)
    x = ps.multi_reference()
    y = Sines(x.offset, x.amplitudes, x.frequencies, x.phases + math.pi / 2, unit="m")
    return x, y


def make_controllers(stage, fs):
    t0 = time.perf_counter()
    gains = {
        "aismc": design_aismc(stage, fs=fs),
        "pid": design_pid(stage, fs=fs),
        "smc": design_smc(stage, fs=fs),
        "smc-pi": design_smc_pi(stage, fs=fs, span=(10e-6, 40e-6)),
    }
    cls = {"aismc": AISMC, "pid": ps.PID, "smc": SMC, "smc-pi": SMCPI}
    print(f"designs at {fs:g} Hz in {time.perf_counter() - t0:.1f} s: AISMC f_n = {gains['aismc'].f_n:.4g} Hz, "
          f"p_o = {gains['aismc'].p_o / 2 / math.pi:.4g} Hz, a = {gains['aismc'].a:.4g} 1/s, l0 = {gains['aismc'].l0:.3g}; "
          f"B1 K_I = {gains['pid'].ki:.3g} V/(m s); B2 K = {gains['smc'].K:.4g} m/s^2, "
          f"f_s = {gains['smc'].surface_bandwidth:.4g} Hz; B3 K = {gains['smc-pi'].smc.K:.4g} m/s^2")
    return {k: (lambda k=k: cls[k](gains[k])) for k in gains}, gains


def run_table(fs: float, seed: int) -> bool:
    stage = ps.digital_twin()
    makers, gains = make_controllers(stage, fs)
    results = {k: [] for k in makers}
    extra = {}
    for ci, (name, freq, dur, win) in enumerate(CASES):
        rx, ry = references(freq)
        for k, make in makers.items():
            res = ps.simulate(stage, axis=("x", "y"), controller={"x": make(), "y": make()},
                              reference={"x": rx, "y": ry}, duration=dur, fs=fs, seed=seed)
            w = res.window(dur - win)
            e = res.error[w, 0]
            rng = float(np.ptp(res.r[w, 0]))
            e_rms, e_max = 1e3 * math.sqrt(float(np.mean(e * e))) / rng, 1e3 * float(np.max(np.abs(e))) / rng
            u = res.u[w, 0]
            sat = float(np.mean((u <= 0.0) | (u >= 7.5)))
            results[k].append((e_rms, e_max, sat))
            if k == "aismc":
                kh = res.monitors["K_hat"][w, 0]
                extra[name] = (float(np.mean(kh)), float(np.max(kh)), float(np.std(np.diff(u))))
    # table
    W = 27
    head = f"{'reference':<11}" + "".join(f"| {LABEL[k]:<{W}}" for k in makers)
    print("\ne_rms / e_max [per mille of range] on the full-realism twin at "
          f"{fs:g} Hz (X axis; in brackets the METHOD §6.6 prototype)")
    print(head)
    print("-" * len(head))
    for ci, (name, *_rest) in enumerate(CASES):
        row = f"{name:<11}"
        for k in makers:
            er, em, sat = results[k][ci]
            pr, pm = PROTOTYPE[k][ci]
            cell = f"{er:.3g}/{em:.3g}{'*' if sat > 0 else ''} [{pr:.3g}/{pm:.3g}]"
            row += f"| {cell:<{W}}"
        print(row)
    print("(* = output at a voltage limit inside the window)")
    print("\nAISMC adaptive gain over the window (mean / max, m/s^2; K_max = "
          f"{gains['aismc'].K_max:.4g}) and std of the voltage increments:")
    for name, (km, kx, du) in extra.items():
        print(f"  {name:<11} K_hat {km:7.3g} / {kx:7.3g}   std(du) {du * 1e3:.3g} mV")
    # verdicts
    ok = True
    a_multi = results["aismc"][-1][0]
    a_50 = results["aismc"][4][0]
    checks = [("AISMC multi e_rms <= 1.5 per mille", a_multi <= 1.5)]
    for k in ("pid", "smc", "smc-pi"):
        checks.append((f"AISMC multi >= 3x better than {LABEL[k]} ({results[k][-1][0] / a_multi:.3g}x)",
                       results[k][-1][0] >= 3 * a_multi))
    checks.append(("AISMC 50 Hz e_rms <= 8 per mille", a_50 <= 8.0))
    for k in ("pid", "smc", "smc-pi"):
        checks.append((f"AISMC 50 Hz better than {LABEL[k]} ({results[k][4][0] / a_50:.3g}x)", results[k][4][0] > a_50))
    checks.append(("AISMC: no saturation in any window", all(r[2] == 0 for r in results["aismc"])))
    checks.append(("AISMC: K_hat below half of K_max", all(v[1] < 0.5 * gains["aismc"].K_max for v in extra.values())))
    print()
    for text, good in checks:
        print(f"  [{'PASS' if good else 'FAIL'}] {text}")
        ok &= good
    return ok


def _best(fn, repeat):
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run_timing(fs: float) -> bool:
    stage = ps.digital_twin()
    g = design_aismc(stage, fs=fs, auto=False)
    dt = 1.0 / fs
    # 1. step() from Python, with the open-loop kernel through the same call as the anchor
    n = 200_000
    ref = ps.multi_reference().sample(n, dt)
    y = ref[:, 0] + 1e-8 * np.sin(np.arange(n))
    yl, rl, rdl, rddl = y.tolist(), ref[:, 0].tolist(), ref[:, 1].tolist(), ref[:, 2].tolist()

    def loop(c):
        st = c.step
        for k in range(n):
            st(yl[k], rl[k], rdl[k], rddl[k])

    a, o = AISMC(g), OpenLoop(dt)
    loop(a), loop(o)  # warm up (compile / load from cache)
    t_a = _best(lambda: (a.reset(), loop(a)), 3) / n
    t_o = _best(lambda: (o.reset(), loop(o)), 3) / n
    # 2. inside the compiled loop: AISMC minus open loop, same plant, same array inputs
    m = 400_000
    plant = stage.ideal()
    R = ps.multi_reference().sample(m, dt)
    U = np.zeros((m, 3))
    U[:, 0] = 2.0
    sim_a = lambda: ps.simulate(plant, controller=AISMC(g), reference=R, duration=m * dt, fs=fs, substeps=1)  # noqa: E731
    sim_o = lambda: ps.simulate(plant, excitation=U, duration=m * dt, fs=fs, substeps=1)  # noqa: E731
    sim_a(), sim_o()
    ts_a, ts_o = _best(sim_a, 7), _best(sim_o, 7)
    per_step = (ts_a - ts_o) / m
    print(f"\ncost of one controller period at {fs:g} Hz")
    print(f"  AISMC step() from Python     {t_a * 1e6:8.3f} us   (anchor: open-loop kernel through the same call "
          f"{t_o * 1e6:.3f} us; difference {max(t_a - t_o, 0) * 1e6:.3f} us)")
    print(f"  simulation of {m} periods (ideal plant, 1 RK4 step per period): AISMC {ts_a:.4f} s, open loop "
          f"{ts_o:.4f} s (anchor)")
    print(f"  AISMC kernel step inside the compiled loop   {per_step * 1e6:8.4f} us per step (target <= 1 us)")
    good = per_step <= 1e-6
    print(f"  [{'PASS' if good else 'FAIL'}] kernel step <= 1 us")
    return good


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fs", type=float, default=20000.0, help="sampling rate [Hz] (default 20000)")
    ap.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    ap.add_argument("--no-timing", action="store_true", help="skip the cost measurement")
    ap.add_argument("--no-table", action="store_true", help="skip the comparison table")
    a = ap.parse_args(argv)
    ok = True
    if not a.no_table:
        ok &= run_table(a.fs, a.seed)
    if not a.no_timing:
        ok &= run_timing(a.fs)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
