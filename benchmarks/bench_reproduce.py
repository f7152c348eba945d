"""Fast study (issue 16 item 2): wall time of ``piezostage reproduce`` with ``--jobs 1`` and ``--jobs 2``,
side by side, with the phases each run reports (``run.json``), and whether the results are unchanged.

    python benchmarks/bench_reproduce.py                    # the full study, --jobs 1 and 2 (about 1-2 min)
    python benchmarks/bench_reproduce.py --quick            # reproduce --quick
    python benchmarks/bench_reproduce.py --other PATH       # and the same runs with another tree's src/
    python benchmarks/bench_reproduce.py --repeat 2         # best of 2 per row

Each run is a fresh ``piezostage reproduce --quiet --jobs J`` process of the tree (numba's cache warm:
one untimed run first); the rows alternate within a round. "results" compares ``metrics.json`` and
``designs.json`` (which hold no timings) byte for byte with the first row's. Goal: the full study
<= 12 s on this machine (27 s at the time of the issue).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# the console script, as `piezostage` runs it (a tree without `script` runs `main` and the interpreter's exit)
CLI = "import sys; from piezostage import cli; sys.exit(getattr(cli, \"script\", cli.main)())"
PHASES = ("identification_s", "identification_fit_s", "design_s", "loops_s", "experiments_s", "learning_s",
          "robustness_s", "compare_s", "figures_report_s")


def run(tree: Path, jobs: int, out: Path, quick: bool) -> tuple[float, float]:
    """(wall [s], CPU [s] of the run's processes: the study's and its workers')"""
    env = dict(os.environ, PYTHONPATH=str(tree / "src"))
    cmd = [sys.executable, "-c", CLI, "reproduce", "--quiet", "--jobs", str(jobs), "--out", str(out)]
    if quick:
        cmd.append("--quick")
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"reproduce --jobs {jobs} ({tree}) failed with exit {r.returncode}:\n{r.stderr[-2000:]}")
    return dt, (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--other", type=Path, default=None, help="another tree (its src/) run side by side")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    a = ap.parse_args()
    trees = {"this tree": REPO} | ({"other tree": a.other.resolve()} if a.other else {})
    rows = [(t, j) for t in trees for j in a.jobs]
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        run(REPO, 1, d / "warm", a.quick)  # compile / load numba's cache once
        if a.other:
            run(trees["other tree"], 1, d / "warm-other", a.quick)
        best, timings, cpu = {}, {}, {}
        for i in range(a.repeat):
            for tree, jobs in rows:
                out = d / f"{tree.replace(' ', '-')}-{jobs}-{i}"
                t, c = run(trees[tree], jobs, out, a.quick)
                cpu[tree, jobs] = min(c, cpu.get((tree, jobs), float("inf")))
                if t < best.get((tree, jobs), float("inf")):
                    best[tree, jobs] = t
                    timings[tree, jobs] = (json.loads((out / "run.json").read_text())["timings"], out)
        ref_out = timings[rows[0]][1]
        print(f"reproduce{' --quick' if a.quick else ''}, best of {a.repeat}, {os.cpu_count()} cores; "
              + ", ".join(f"{k}: {v}" for k, v in trees.items()))
        print("| tree | --jobs | wall [s] | vs first row | CPU [s] | total_s | " + " | ".join(p[:-2] for p in PHASES)
              + " | results |")
        print("|" + " --- |" * (7 + len(PHASES)))
        base = best[rows[0]]
        for tree, jobs in rows:
            tm, out = timings[tree, jobs]
            same = all((out / f).read_bytes() == (ref_out / f).read_bytes() for f in ("metrics.json", "designs.json"))
            print(f"| {tree} | {jobs} | {best[tree, jobs]:.1f} | {base / best[tree, jobs]:.2f}x | {cpu[tree, jobs]:.1f} | "
                  f"{tm['total_s']:.1f} | "
                  + " | ".join(f"{tm.get(p, float('nan')):.1f}" for p in PHASES)
                  + f" | {'identical' if same else 'DIFFERENT'} |")


if __name__ == "__main__":
    main()
