"""The virtual GCS controller: how much faster than real time it runs, and what a trial through
PIPython costs.

    python benchmarks/bench_gcs.py            # about a minute on an idle 2-core machine
    python benchmarks/bench_gcs.py --seconds 2

Part 1 (no network): ``VirtualController.advance`` over ``--seconds`` of controller time, three
coupled axes of the full twin at 20 kHz, in the three ways it can run -- all axes open loop (one
compiled call per block), all axes under the PID servo (one compiled call per block), and mixed
servo states (cycle by cycle through the same kernels) -- against the anchor ``simulate()`` of the
same three-axis run, timed side by side. The real-time factor is controller seconds per wall
second; real time needs >= 1 with room for the command traffic.
Part 2: PIPython (``GCSDevice(gateway=PISocket(...))`` inside ``ps.deploy.pi.PIStage``) against the
lockstep server on loopback: one open-loop trial of the paper's multi-frequency excitation (0.5 s,
10 000 points up, 30 000 values back), its wall time and what share is the twin's computation.
Part 3: the same trial on the real-time server (wall time = the signal's length + the traffic).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
import timeit
from pathlib import Path

import numpy as np

import piezostage as ps
from piezostage.deploy.gcs import Session, VirtualController

FS = 20_000.0
REPO = Path(__file__).resolve().parents[1]


def _best(fn, repeat=3):
    """best wall time of ``repeat`` calls [s]"""
    return min(timeit.repeat(fn, number=1, repeat=repeat))


def part1(seconds: float, gains) -> None:
    n = int(seconds * FS)
    twin = ps.digital_twin()
    vc = VirtualController(twin, servo=gains, lockstep=True)
    s = Session(vc)
    modes = {
        "all open loop (block)": ["SVA 1 3.0 2 2.0 3 1.0"],
        "all closed loop, PID (block)": ["SVO 1 1 2 1 3 1", "MOV 1 30 2 20 3 10"],
        "mixed: 1 closed, 2-3 open (cycle by cycle)": ["SVO 1 1", "MOV 1 30", "SVA 2 2.0"],
    }
    rows = []
    for name, script in modes.items():
        def run():
            vc.reboot()
            for line in script:
                s.handle("line", line)
            vc.advance(n)
        t = _best(run)
        rows.append((name, t))
    ctrls = {a: ps.controllers.serialization.controller_from_gains(gains) for a in "xyz"}
    refs = {a: np.full(n, v) for a, v in zip("xyz", (30e-6, 20e-6, 10e-6))}
    t_sim = _best(lambda: ps.simulate(twin, duration=seconds, fs=FS, axis=("x", "y", "z"), controller=ctrls,
                                      reference=refs))
    print(f"\nPart 1: {seconds:g} s of controller time, three coupled axes of the full twin at {FS:g} Hz, best of 3")
    print("| mode | wall [s] | real-time factor | / simulate() of the closed loop |")
    print("|---|---|---|---|")
    for name, t in rows:
        print(f"| {name} | {t:.3f} | {seconds / t:.1f}x | {t / t_sim:.2f} |")
    print(f"| anchor: simulate(), 3 axes, PID | {t_sim:.3f} | {seconds / t_sim:.1f}x | 1 |")


class _Server:
    """``piezostage serve-gcs`` in its own process (as a user runs it: PIPython's busy-waiting reads
    would otherwise share one interpreter lock with the server)"""

    def __init__(self, *args):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")]))
        self.proc = subprocess.Popen([sys.executable, "-m", "piezostage.cli", "serve-gcs", "--port", "0", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
        line = self.proc.stdout.readline()
        if not line.startswith("port "):
            raise RuntimeError(f"serve-gcs did not start: {line!r}")
        self.url = f"pi://127.0.0.1:{int(line.split()[1])}"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(60)


def part2() -> None:
    from piezostage.deploy import pi

    sig, dur = pi.excitation_signal("paper-multi")
    with _Server("--lockstep") as srv, pi.PIStage(srv.url) as stage:
        times = []
        for _ in range(3):
            stage.device.RBT()
            t0 = time.perf_counter()
            stage.run_trial(sig, duration=dur)
            times.append(time.perf_counter() - t0)
    t_twin = _best(lambda: ps.simulate(ps.digital_twin(), duration=dur, fs=FS, axis=("x", "y", "z"),
                                       excitation={"x": sig, "y": 0.0, "z": 0.0}))
    print(f"\nPart 2: PIStage.run_trial(paper-multi, {dur:g} s) through PIPython, lockstep serve-gcs on loopback")
    print(f"trial wall time: best {min(times):.3f} s, median {np.median(times):.3f} s; the twin's share "
          f"(simulate of the same run, this process): {t_twin:.3f} s = {100 * t_twin / min(times):.0f} %")


def part3() -> None:
    from piezostage.deploy import pi

    sig, dur = pi.excitation_signal("paper-multi")
    with _Server() as srv, pi.PIStage(srv.url) as stage:
        t0 = time.perf_counter()
        trial = stage.run_trial(sig, duration=dur)
        wall = time.perf_counter() - t0
    print(f"\nPart 3: the same trial on the real-time serve-gcs: {trial.n} samples, wall {wall:.3f} s for "
          f"{dur:g} s of signal")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=1.0)
    args = ap.parse_args()
    print(f"load average: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    gains = ps.design_pid(ps.digital_twin(), fs=FS)
    part1(args.seconds, gains)
    part2()
    part3()
    print(f"\nload average: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
