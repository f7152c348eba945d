"""FMU step cost: a controller FMU and the twin FMU driven through FMPy, against the exported C called directly.

    python benchmarks/bench_fmu.py            # about half a minute

For each built-in family designed for the twin at 10 kHz, over the same inputs (y of a closed-loop
twin run, tiled; reference with derivatives):
  * FMU via FMPy: per period ``setReal(y, r, r_dot, r_ddot)``, ``doStep(1/fs)``, ``getReal(u)`` through
    FMPy's FMI 2.0 binding (what a Python co-simulation master pays), 20 000 periods;
  * C export, one C loop: the same exported C, compiled with -O2 -std=c99 -ffp-contract=off, all periods
    in one ctypes call (the code's own cost), 10^6 periods;
  * C export, per-sample ctypes: ``CController.step()`` once per period (a Python caller without FMI).
Ratios are against the C loop (the anchor, measured side by side). Then the closed loop of two FMUs
(``cosimulate``: controller FMU + twin FMU, 0.2 s at 10 kHz) against ``ps.simulate`` of the same loop.
Best of 3 each; the machine's load average is printed beside the numbers.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

import piezostage as ps
from piezostage.controllers.serialization import controller_from_gains
from piezostage.deploy import load_c
from piezostage.deploy.fmu import FMUSlave, cosimulate, export_controller_fmu, export_plant_fmu

FS = 10_000.0
N_C = 1_000_000
N_FMU = 20_000


def _best(fn, repeat=3):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def main():
    twin = ps.digital_twin()
    designs = {"aismc": ps.design_aismc(twin, fs=FS, auto=False), "pid": ps.design_pid(twin, fs=FS),
               "smc": ps.design_smc(twin, fs=FS), "smc-pi": ps.design_smc_pi(twin, fs=FS)}
    ref = ps.multi_reference()
    sim = ps.simulate(twin, duration=0.5, fs=FS, controller=controller_from_gains(designs["pid"]), reference=ref)
    y = np.resize(sim.y[:, 0], N_C)
    R = np.resize(ref.sample(sim.y.shape[0], 1 / FS), (N_C, 3))
    print(f"load average {os.getloadavg()[0]:.2f}; fs = {FS:g} Hz")
    print("| controller | FMU via FMPy [us/step] | C export, C loop [ns/step] | FMU / C loop | C export, per-sample "
          "ctypes [us/step] | per-sample ctypes / C loop |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, gains in designs.items():
            fmu = export_controller_fmu(gains, tmp / f"{name}.fmu")
            c = load_c(gains, "ctl", build_dir=tmp / name)

            def c_loop():
                c.reset()
                c.run(y, R[:, 0], R[:, 1], R[:, 2], monitors=False)

            def c_step():
                c.reset()
                for k in range(N_FMU):
                    c.step(y[k], R[k, 0], R[k, 1], R[k, 2])

            with FMUSlave(fmu.path) as s:
                vin, vu = s.vr(["y", "r", "r_dot", "r_ddot"]), s.vr(["u"])
                rows = [[float(y[k]), float(R[k, 0]), float(R[k, 1]), float(R[k, 2])] for k in range(N_FMU)]

                def fmu_loop():
                    s.reset()
                    for row in rows:
                        s.fmu.setReal(vin, row)
                        s.do_step()
                        s.fmu.getReal(vu)

                t_fmu = _best(fmu_loop) / N_FMU
            t_c = _best(c_loop) / N_C
            t_step = _best(c_step) / N_FMU
            print(f"| {name} | {t_fmu * 1e6:.2f} | {t_c * 1e9:.1f} | {t_fmu / t_c:.0f} | {t_step * 1e6:.2f} | "
                  f"{t_step / t_c:.0f} |")
        ctrl_fmu = export_controller_fmu(designs["aismc"], tmp / "aismc.fmu")
        plant_fmu = export_plant_fmu("twin", tmp / "stage.fmu", fs=FS)
        quiet = twin.replace(realism=twin.realism.replace(noise_rms=0.0))
        dur = 0.2
        t_cosim = _best(lambda: cosimulate(ctrl_fmu.path, plant_fmu.path, ref, duration=dur,
                                           plant_parameters={"noise_rms": 0.0}))
        ctrl = controller_from_gains(designs["aismc"])
        ps.simulate(quiet, duration=dur, fs=FS, controller=ctrl, reference=ref)  # compiled
        t_sim = _best(lambda: ps.simulate(quiet, duration=dur, fs=FS, controller=ctrl, reference=ref))
        n = int(round(dur * FS))
        print(f"\nclosed loop aismc + twin, {n} periods: cosimulate (two FMUs via FMPy) {t_cosim / n * 1e6:.1f} us/period,"
              f" ps.simulate {t_sim / n * 1e6:.2f} us/period, ratio {t_cosim / t_sim:.0f}")


if __name__ == "__main__":
    main()
