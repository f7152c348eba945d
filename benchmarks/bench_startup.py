"""Quick start (issue 16 item 3): process wall time of ``piezostage --help``, ``piezostage CMD --help``,
error exits and ``import piezostage``, against ``python -c pass`` run side by side, and the heavy
modules (numba, scipy, matplotlib, dask, control) each one imports.

    python benchmarks/bench_startup.py                     # best of 5 per row (about 30 s on 2 cores)
    python benchmarks/bench_startup.py 9                   # best of 9
    python benchmarks/bench_startup.py 5 /path/to/other    # and the same rows with another tree's src/,
                                                           # side by side (e.g. a worktree of the old main)

Every row runs in a fresh interpreter of this tree (``PYTHONPATH=src``), the CLI as its console
script does (``piezostage.cli.script``); the rounds alternate the rows so that a busy
machine slows all of them alike. Goal: ``--help`` and ``import piezostage`` <= 0.3 s.
The modules are read from ``python -X importtime`` of one extra run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("numba", "scipy", "matplotlib", "dask", "distributed", "control", "llvmlite", "pandas", "pydantic")
# the console script, as `piezostage` runs it (a tree without `script` runs `main` and the interpreter's exit)
CLI = "import sys; from piezostage import cli; sys.exit(getattr(cli, \"script\", cli.main)())"


def rows(tmp: Path) -> list[tuple[str, list[str]]]:
    missing = str(tmp / "missing.csv")
    py = [sys.executable]
    return [
        ("python -c pass (anchor)", py + ["-c", "pass"]),
        ("import piezostage", py + ["-c", "import piezostage"]),
        ("piezostage --help", py + ["-c", CLI, "--help"]),
        ("piezostage reproduce --help", py + ["-c", CLI, "reproduce", "--help"]),
        ("piezostage simulate --help", py + ["-c", CLI, "simulate", "--help"]),
        ("piezostage design --help (lists the controller families)", py + ["-c", CLI, "design", "--help"]),
        ("error: reproduce --jobs 0", py + ["-c", CLI, "reproduce", "--jobs", "0", "--out", str(tmp / "o")]),
        ("error: identify MISSING.csv", py + ["-c", CLI, "identify", missing, "--out", str(tmp / "o")]),
        ("error: simulate --excitation bogus", py + ["-c", CLI, "simulate", "--out", str(tmp / "o"),
                                                     "--excitation", "bogus"]),
        ("error: design MISSING.json", py + ["-c", CLI, "design", str(tmp / "missing.json"), "--family",
                                             "aismc", "--out", str(tmp / "c.json")]),
    ]


def wall(cmd, env) -> tuple[float, int]:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, r.returncode


def heavy_modules(cmd, env) -> list[str]:
    r = subprocess.run([cmd[0], "-X", "importtime", *cmd[1:]], env=env, capture_output=True, text=True)
    tops = {line.split("|")[-1].strip().split(".")[0] for line in r.stderr.splitlines() if line.startswith("import time:")}
    return sorted(tops & set(HEAVY))


def main(repeat: int = 5, other: Path | None = None) -> None:
    trees = {"this tree": REPO} | ({"other tree": other.resolve()} if other is not None else {})
    envs = {k: dict(os.environ, PYTHONPATH=str(root / "src"), NUMBA_NUM_THREADS="1") for k, root in trees.items()}
    with tempfile.TemporaryDirectory() as d:
        table = rows(Path(d))
        runs = [(tree, name, cmd) for name, cmd in table for tree in trees]
        for tree, _, cmd in runs:  # warm: byte code and numba's cache written once
            wall(cmd, envs[tree])
        best = {(tree, name): float("inf") for tree, name, _ in runs}
        codes = {}
        for _ in range(repeat):
            for tree, name, cmd in runs:
                t, codes[tree, name] = wall(cmd, envs[tree])
                best[tree, name] = min(best[tree, name], t)
        print(f"best of {repeat}, {os.cpu_count()} cores, python {sys.version.split()[0]}, "
              + ", ".join(f"{k}: {v}" for k, v in trees.items()))
        print("| run | tree | exit | wall [s] | / python -c pass | heavy modules imported |")
        print("| --- | --- | --- | --- | --- | --- |")
        for tree, name, cmd in runs:
            anchor = best[tree, table[0][0]]
            mods = ", ".join(heavy_modules(cmd, envs[tree])) or "none"
            print(f"| {name} | {tree} | {codes[tree, name]} | {best[tree, name]:.3f} | {best[tree, name] / anchor:.2f} "
                  f"| {mods} |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5, Path(sys.argv[2]) if len(sys.argv) > 2 else None)
