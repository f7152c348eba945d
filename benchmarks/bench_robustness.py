"""Robustness of the default designs (issue 10 must-shows): every built-in family designed with its
defaults for the twin, run on the same perturbed plants.

    python benchmarks/bench_robustness.py                     # 256 draws x 4 controllers, several minutes
    python benchmarks/bench_robustness.py --draws 64 --only aismc
    python benchmarks/bench_robustness.py --aismc-kw variant=as-written

Plants: the twin's nominal x axis with its realism (noise, quantisation, delay, lags, second mode,
creep) but without its fixed mismatch, which the deviations replace. Reference: the multi-frequency
reference, 0.4 s at 20 kHz, RMS error over the last half in per mille of the reference range.

Part 1: mass x2, stiffness x0.7 and x1.3, each alone (and the nominal plant): RMS / max error and
whether the supervisor tripped (issue 10: AISMC <= 1.5 per mille, no trip).
Part 2: the draws of the uncertainty set (default uniform +-30 % in m, k, beta0, sigma1, psi3 and
+-10 % in T, seed 0; the same draws for every controller): median, q90, worst, draws above 2.5,
failed draws and supervisor trips (``n_tripped``); issue 10: AISMC worst <= 2.5 and <= 3x the
median, median <= 0.8. Part 3: the AISMC's worst draws with their factors.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import piezostage as ps
from piezostage import tuning
from piezostage.controllers import registry
from piezostage.tuning import DEFAULT_UNCERTAINTY, STANDARD_CASES, deviation_cases, uncertainty_study


def _kw(items):
    out = {}
    for item in items:
        k, _, v = item.partition("=")
        try:
            out[k] = float(v)
        except ValueError:
            out[k] = v
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=0.4)
    ap.add_argument("--fs", type=float, default=20e3)
    ap.add_argument("--uncertainty", default=DEFAULT_UNCERTAINTY)
    ap.add_argument("--only", nargs="*", default=None, help="families to run (default: every built-in one)")
    ap.add_argument("--aismc-kw", nargs="*", default=[], help="extra design_aismc options, NAME=VALUE")
    args = ap.parse_args(argv)
    twin = ps.digital_twin()
    ref = ps.multi_reference()
    designs = {}
    for fam in tuning.families():
        if fam.design is None or fam.name not in registry.builtin_names():
            continue
        if args.only and fam.name not in args.only:
            continue
        opts = _kw(args.aismc_kw) if fam.name == "aismc" else {}
        if fam.plant_inputs is not None:
            opts.update(fam.plant_inputs(twin, fs=args.fs, span=(10e-6, 40e-6), seed=0))
        t0 = time.perf_counter()
        g = fam.design_gains(twin, fs=args.fs, **opts)
        designs[fam.name] = (fam, fam.make(g))
        extra = f", f_n = {g.f_n:.4g} Hz, k_adapt = {g.k_adapt:g} 1/s" if fam.name == "aismc" else ""
        print(f"designed {fam.name} in {time.perf_counter() - t0:.1f} s{extra}")

    print(f"\npart 1: single deviations (twin realism without its mismatch, multi, {args.duration:g} s, last half, "
          f"seed {args.seed}) RMS / max [per mille], trip")
    names = list(STANDARD_CASES)
    print(f"{'controller':<10}" + "".join(f"{n:>24}" for n in names))
    for name, (fam, ctrl) in designs.items():
        cases = deviation_cases(ctrl, twin, reference=ref, duration=args.duration, seed=args.seed)
        cells = [f"{c.e_rms_permille:8.3g} / {c.e_max_permille:<7.3g}{'TRIP' if c.tripped else 'ok':>5}" for c in cases]
        print(f"{name:<10}" + "".join(f"{c:>24}" for c in cells))

    print(f"\npart 2: {args.draws} draws of {args.uncertainty} (seed {args.seed}), RMS [per mille]")
    print(f"{'controller':<10}{'median':>9}{'q90':>9}{'worst':>9}{'worst/med':>10}{'> 2.5':>7}{'failed':>7}"
          f"{'tripped':>8}{'time s':>8}")
    studies = {}
    for name, (fam, ctrl) in designs.items():
        t0 = time.perf_counter()
        st = uncertainty_study(ctrl, twin, args.uncertainty, reference=ref, duration=args.duration, draws=args.draws,
                               seed=args.seed)
        studies[name] = st
        print(f"{name:<10}{st.median:9.3g}{st.quantile(0.9):9.3g}{st.worst:9.3g}{st.worst / st.median:10.3g}"
              f"{st.above(2.5):7d}{st.n_failed:7d}{st.n_tripped:8d}{time.perf_counter() - t0:8.1f}")
    if "aismc" in studies:
        st = studies["aismc"]
        met = st.worst <= 2.5 and st.worst <= 3 * st.median and st.median <= 0.8 and st.n_failed == 0
        print(f"AISMC target (worst <= 2.5 and <= 3x median, median <= 0.8, every draw runs): "
              f"{'met' if met else 'NOT met'}")
        print("\npart 3: the AISMC's worst draws (relative factors)")
        fields = list(st.factors)
        print(f"{'draw':>5}{'rms':>8}" + "".join(f"{f:>8}" for f in fields)
              + "".join(f"{n:>8}" for n in (*designs,) if n != "aismc"))
        for i in st.worst_draws(10):
            others = "".join(f"{studies[n].e_rms_permille[i]:8.3g}" for n in designs if n != "aismc")
            print(f"{i:5d}{st.e_rms_permille[i]:8.3g}" + "".join(f"{st.factors[f][i]:8.3f}" for f in fields) + others)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
