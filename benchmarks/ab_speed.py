"""A/B speed of two source trees of piezostage on a shared, loaded machine: "did this change make it slower?"

    git archive main | tar -x -C /tmp/base            # the tree to compare against
    python benchmarks/ab_speed.py --base /tmp/base/src [--rounds 8]

Alternates fresh processes of the two trees (``PYTHONPATH`` = this checkout's ``src`` and ``--base``),
``--rounds`` times each. Every process times, in **CPU time of its own thread** (``time.thread_time``:
the time spent waiting for a core on a loaded machine does not count; wall-clock figures of a
2-core machine running other sessions vary by 2x from minute to minute):

* ``simulate``: a 1 s closed loop of the twin's x axis at 10 kHz (10 RK4 substeps, full realism)
  with each built-in controller (the fused loop with the controller dispatched by kind, as
  ``bench_simulation.py`` measures it for PID), best of 10;
* ``C``: the exported C step over 10^6 samples (one ctypes call of the C loop), best of 5.

It prints the minimum over all rounds per tree and the ratio (this tree / base): 1.00 is "no change";
the spread between rounds is printed beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

CHILD = r'''
import json, time
import numpy as np
import piezostage as ps
from piezostage.deploy import find_compiler, load_c
twin = ps.digital_twin()
fs = 10e3
gains = {"pid": ps.design_pid(twin, fs=fs), "aismc": ps.design_aismc(twin, fs=fs, auto=False),
         "smc": ps.design_smc(twin, fs=fs), "smc-pi": ps.design_smc_pi(twin, fs=fs)}
from piezostage.controllers.serialization import controller_from_gains
ref = ps.multi_reference()
out = {}
for name, g in gains.items():
    c = controller_from_gains(g)
    ps.simulate(twin, controller=c, reference=ref, duration=0.01, fs=fs)
    ts = []
    for _ in range(10):
        t0 = time.thread_time()
        ps.simulate(twin, controller=c, reference=ref, duration=1.0, fs=fs)
        ts.append(time.thread_time() - t0)
    out["simulate " + name] = min(ts) * 1e3
if find_compiler():
    n = 1_000_000
    R = ref.sample(n, 1 / fs)
    y = R[:, 0] + np.random.default_rng(0).normal(0, 2e-8, n)
    for name, g in gains.items():
        cc = load_c(g, "ab")
        ts = []
        for _ in range(5):
            cc.reset()
            t0 = time.thread_time()
            cc.run(y, R[:, 0], R[:, 1], R[:, 2], monitors=False)
            ts.append(time.thread_time() - t0)
        out["C step " + name] = min(ts) / n * 1e9
print(json.dumps(out))
'''

UNITS = {"simulate": "ms per 1 s", "C step": "ns per step"}


def _run(src: str) -> dict:
    env = dict(os.environ, PYTHONPATH=src)
    proc = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"the run with PYTHONPATH={src} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="src folder of the tree to compare against")
    ap.add_argument("--rounds", type=int, default=8, help="alternating runs of each tree")
    args = ap.parse_args()
    here = str(Path(__file__).resolve().parents[1] / "src")
    base = str(Path(args.base).resolve())
    runs = {"this": [], "base": []}
    for _ in range(args.rounds):
        for who, src in (("base", base), ("this", here)):
            runs[who].append(_run(src))
    load = os.getloadavg()[0]
    print(f"ab_speed  {time.strftime('%Y-%m-%d %H:%M')}  this = {here}  base = {base}  rounds = {args.rounds}  "
          f"load average {load:.1f}  (CPU time of the timing thread; best over the rounds, and the worst round)")
    print(f"{'figure':18s} {'unit':12s} {'base best':>10s} {'worst':>8s} {'this best':>10s} {'worst':>8s} "
          f"{'this / base':>12s}")
    for key in runs["this"][0]:
        a = [r[key] for r in runs["base"] if key in r]
        b = [r[key] for r in runs["this"]]
        unit = UNITS[key.rsplit(" ", 1)[0]]
        print(f"{key:18s} {unit:12s} {min(a):10.2f} {max(a):8.2f} {min(b):10.2f} {max(b):8.2f} {min(b) / min(a):12.3f}")


if __name__ == "__main__":
    main()
