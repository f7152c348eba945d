"""The supervisor (controllers/supervisor.py): margins on the nominal designs, detection time on unstable ones.

    python benchmarks/bench_supervisor.py            # about a minute (most of it the AISMC design)
    python benchmarks/bench_supervisor.py --fs 10000

Part 1, no false trip: the default design of every built-in family for the full-realism twin at ``fs``,
on the multi-frequency reference (0.75 s), the 20 um transient (0.1 s) and the 50 Hz sine (0.2 s), with
the default supervisor: whether it tripped, and the peaks of what it watches against its bounds (the
voltage activity, the 1 ms exponential mean of |u_k - u_{k-1}| of the applied voltage, and |r - y|).

Part 1 also prints the longest stretch of the applied voltage at one of its limits (the pinned-output
check needs 2 ms there together with an error that grows or asks for the other direction).

Part 2, detection: deliberately unstable loops on the same twin: the AISMC forced far too aggressive
(LQR bandwidth 3x and 5x the design's) and sign errors (the PID's K_P, K_I, K_D negated; the AISMC's
input gain g_u negated in its packed parameters, as with a reversed amplifier), from rest on the
transient reference. Printed: the trip time and cause (issue 10 target: within 5 ms), the final
voltage, and where the stage rests over the last 10 ms of a 50 ms run (inside its travel
[0, x(u_max)]); beside it the same loop with the supervisor off, and with the "integral" safe action
(where the stage is over the last 10 ms of 0.3 s, against its safe position).
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

import piezostage as ps
from piezostage import tuning
from piezostage.controllers import registry
from piezostage.controllers.supervisor import TRIP_CAUSES, Supervisor
from piezostage.models.statics import reachable_band
from piezostage.testing import with_input_sign_error


def activity_peak(u, fs, tau=1e-3):
    a, peak, al = 0.0, 0.0, -math.expm1(-1.0 / (fs * tau))
    for d in np.abs(np.diff(u)):
        a += al * (d - a)
        peak = max(peak, a)
    return peak


def longest_pinned(u, lo, hi, fs):
    """longest run of samples at a voltage limit [ms]"""
    at = (u <= lo + 1e-6) | (u >= hi - 1e-6)
    best = run = 0
    for a in at:
        run = run + 1 if a else 0
        best = max(best, run)
    return best / fs * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fs", type=float, default=20e3)
    args = ap.parse_args(argv)
    fs = args.fs
    twin = ps.digital_twin()
    refs = {"multi": (ps.multi_reference(), 0.75), "transient": (ps.transient_reference(), 0.1),
            "sine-50hz": (ps.sine_reference(50.0), 0.2)}
    print(f"part 1: default designs on the full-realism twin at {fs:g} Hz, default supervisor")
    print(f"{'controller':<10}{'reference':<12}{'tripped':>8}{'activity peak':>15}{'bound':>8}{'max|r-y| um':>13}"
          f"{'bound':>8}{'pinned ms':>11}")
    designs = {}
    for fam in tuning.families():
        if fam.design is None or fam.name not in registry.builtin_names():
            continue
        opts = {}
        if fam.plant_inputs is not None:
            opts = fam.plant_inputs(twin, fs=fs, span=(10e-6, 40e-6), seed=0)
        designs[fam.name] = g = fam.design_gains(twin, fs=fs, **opts)
        for name, (ref, dur) in refs.items():
            ctrl = fam.make(g)
            res = ps.simulate(twin, controller=ctrl, reference=ref, duration=dur, fs=fs)
            sup = ctrl.supervisor
            e = np.abs(res.r[:, 0] - res.y[:, 0]).max()
            print(f"{fam.name:<10}{name:<12}{'YES' if res.tripped[0] else 'no':>8}{activity_peak(res.u[:, 0], fs):>15.4f}"
                  f"{sup.activity_bound:>8.3f}{e * 1e6:>13.2f}{sup.error_bound * 1e6:>8.1f}"
                  f"{longest_pinned(res.u[:, 0], sup.u_min, sup.u_max, fs):>11.2f}")
    lo, hi = reachable_band(twin.x)
    print(f"\npart 2: unstable loops from rest, transient reference, 50 ms (travel of the twin's x: 0 .. {hi * 1e6:.1f} um)")
    nominal = designs["aismc"]
    pid = designs["pid"]
    cases = {"AISMC, bandwidth x3": ps.AISMC(ps.design_aismc(twin, fs=fs, bandwidth=3 * nominal.f_n, auto=False)),
             "AISMC, bandwidth x5": ps.AISMC(ps.design_aismc(twin, fs=fs, bandwidth=5 * nominal.f_n, auto=False)),
             "PID, gain sign error": ps.PID(dataclasses.replace(pid, kp=-pid.kp, ki=-pid.ki, kd=-pid.kd)),
             "AISMC, g_u sign error": with_input_sign_error(ps.AISMC(nominal))}
    print(f"{'case':<22}{'trip [ms]':>10}  {'cause':<34}{'u end V':>8}{'x last 10 ms um':>18}"
          f"{'off: max|x| um':>16}{'integral: x um (safe)':>26}")
    for name, ctrl in cases.items():
        res = ps.simulate(twin, controller=ctrl, reference=ps.transient_reference(), duration=0.05, fs=fs)
        tail = res.x[-int(0.01 * fs):, 0] * 1e6
        sup = ctrl.supervisor
        ctrl.supervisor = Supervisor.off()
        try:
            r_off = ps.simulate(twin, controller=ctrl, reference=ps.transient_reference(), duration=0.05, fs=fs)
            off_txt = f"{np.abs(r_off.x[-int(0.01 * fs):, 0]).max() * 1e6:.1f}"
        except ps.errors.SimulationError as exc:
            off_txt = f"failed: {str(exc)[:20]}"
        ctrl.supervisor = dataclasses.replace(sup, action="integral")
        r_int = ps.simulate(twin, controller=ctrl, reference=ps.transient_reference(), duration=0.3, fs=fs)
        ti = r_int.x[-int(0.01 * fs):, 0] * 1e6
        int_txt = f"{ti.min():.2f} .. {ti.max():.2f} ({ctrl.supervisor.safe_position * 1e6:.1f})"
        ctrl.supervisor = sup
        t = res.trip_time[0] * 1e3
        cause = {c: f"{k} {c.split(' (')[0][:31]}" for k, c in TRIP_CAUSES.items()}[res.trip_causes[0]]
        print(f"{name:<22}{t:>10.2f}  {cause:<34}{res.u[-1, 0]:>8.3f}"
              f"{f'{tail.min():.2f} .. {tail.max():.2f}':>18}{off_txt:>16}{int_txt:>26}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
