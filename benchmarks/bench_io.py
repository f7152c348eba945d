"""Large records (issue 9 item 5): peak memory and time of ``piezostage identify`` on 1e6 and 1e7 samples.

    python benchmarks/bench_io.py            # 1e6 and 1e7 samples (about 3 minutes on 2 cores)
    python benchmarks/bench_io.py 1e6        # only some sizes

Each record is the ideal digital twin driven at 20 kHz by a 1 Hz sine of 0-5 V in periodic steady
state: 3 s simulated, the last period tiled to 50 s (1e6 samples) or 500 s (1e7 samples, about 8
minutes) and 2 nm of fresh sensor noise added, written as NPZ. ``piezostage identify
REC --family hfm`` (dynamics auto: quasi-static for this slow input) then runs in a fresh process;
its wall time and peak resident memory (``getrusage`` of the child, which includes reading the
record, the fit, the full-rate free-run simulation and the figure) are printed, with what the
command reported (decimation, RMSE). Goal: <= 2 GiB for 1e7 samples. A full-dynamics request on
the 1e7 record is also run: it must be refused with a message (exit 2), quickly.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import piezostage as ps

REPO = Path(__file__).resolve().parents[1]
FS = 20_000.0


def record(n: int, path: Path) -> None:
    st = ps.digital_twin(ideal=True)
    sig = ps.Sines(2.5, [-2.5], [1.0], [0.0])  # 0 .. 5 V, 1 Hz
    res = ps.simulate(st, excitation=sig, duration=3.0, fs=FS)
    P = int(FS)  # one period of the steady state, tiled
    reps = -(-n // P)
    u = np.tile(res.u[-P:, 0], reps)[:n]
    y = np.tile(res.y[-P:, 0], reps)[:n] + 2e-9 * np.random.default_rng(3).standard_normal(n)
    np.savez(path, t=np.arange(n) / FS, u_V=u, y_m=y)
    del res, u, y


def run(args) -> tuple[float, float, int, str]:
    """(wall s, peak RSS GiB, exit code, output) of ``piezostage ARGS`` in a fresh process"""
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    code = ("import resource, subprocess, sys, time; t0 = time.perf_counter(); "
            "r = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
            "dt = time.perf_counter() - t0; "
            "peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss; "
            "print(f'@@ {dt} {peak} {r.returncode}'); print(r.stdout); print(r.stderr, file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code, "piezostage", *args], env=env, capture_output=True, text=True)
    head = next(line for line in r.stdout.splitlines() if line.startswith("@@ "))
    _, wall, peak_kib, rc = head.split()
    return float(wall), int(peak_kib) / 2**20, int(rc), r.stdout + r.stderr


def main(sizes):
    print("| samples | record | command | exit | wall time [s] | peak memory [GiB] | what identify said |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="bench-io-") as tmp:
        tmp = Path(tmp)
        for n in sizes:
            rec = tmp / f"rec_{n}.npz"
            t0 = time.perf_counter()
            record(n, rec)
            t_rec = time.perf_counter() - t0
            size = rec.stat().st_size / 2**20
            cases = [("hfm, dynamics auto", ["--family", "hfm"]),
                     ("prandtl-ishlinskii", ["--family", "prandtl-ishlinskii"])]
            if n >= 10**7:
                cases.append(("hfm, dynamics full (refused)", ["--family", "hfm", "--dynamics", "full"]))
            for label, extra in cases:
                out = tmp / f"model_{n}.json"
                wall, peak, rc, text = run(["identify", str(rec), *extra, "--input", "u_V", "--output", "y_m",
                                            "--out", str(out), "--quiet"])
                said = [ln.strip() for ln in text.splitlines() if ln.startswith(("decimated", "estimation", "error"))
                        or "max_samples" in ln]
                said = "; ".join(" ".join(s.split()) for s in said)[:400]
                print(f"| {n:.0e} | {n / FS:g} s, {size:.0f} MiB NPZ (made in {t_rec:.0f} s) | {label} | {rc} | "
                      f"{wall:.1f} | {peak:.2f} | {said} |", flush=True)


if __name__ == "__main__":
    sizes = [int(float(a)) for a in sys.argv[1:]] or [10**6, 10**7]
    main(sizes)
