"""Where a run came from, kept apart from what it found.

A results folder holds two kinds of files:

* **results**, byte-identical whenever the same config and seeds run again (serial or parallel,
  after an interruption or not): ``metrics.json``, ``designs.json``, every figure, and the reports
  ``report.html`` / ``report.md`` *without* their provenance part;
* **provenance**, true of one run only: ``run.json`` (start date, command line, machine, versions,
  git commit, wall time per phase) and the provenance part at the bottom of each report, between
  :data:`~piezostage.reports.document.PROVENANCE_BEGIN` and ``PROVENANCE_END``.

:func:`study_fingerprint` hashes the results of a folder (reports with the provenance part cut out),
so "the same study" is one comparison: ``study_fingerprint(a) == study_fingerprint(b)``.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

from .document import Fold, Section, Side, Table, strip_provenance
from .sections import fmt

__all__ = ["run_environment", "provenance_section", "study_fingerprint", "RESULT_FILES", "PROVENANCE_FILES"]

#: file patterns of a results folder that are results (see the module docstring)
RESULT_FILES = ("metrics.json", "designs.json", "*.svg", "*.png", "report.html", "report.md")
#: files that describe the run only
PROVENANCE_FILES = ("run.json",)


def _git_commit(start: Path) -> dict | None:
    """{commit, dirty} of the git checkout holding ``start``, when there is one (an installed
    package usually has none)"""
    for parent in (start, *start.parents):
        if (parent / ".git").exists():
            try:
                commit = subprocess.run(["git", "-C", str(parent), "rev-parse", "HEAD"], capture_output=True, text=True,
                                        timeout=5, check=True).stdout.strip()
                dirty = subprocess.run(["git", "-C", str(parent), "status", "--porcelain", "--untracked-files=no"],
                                       capture_output=True, text=True, timeout=5, check=True).stdout.strip()
            except (OSError, subprocess.SubprocessError):
                return None
            return {"commit": commit, "dirty": bool(dirty)}
    return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("numpy", "scipy", "numba", "matplotlib", "control", "pydantic"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def run_environment(argv=None) -> dict:
    """the provenance of this process: version, git commit, command line, machine, libraries"""
    from .. import __version__

    argv = list(sys.argv if argv is None else argv)
    if argv:
        argv[0] = Path(argv[0]).name
    return {"version": __version__, "git": _git_commit(Path(__file__).resolve().parent),
            "command_line": " ".join(shlex.quote(a) for a in argv),
            "python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "cpu": _cpu_model(), "os": platform.platform(terse=True), "libraries": _versions()}


def provenance_section(run: dict, metrics: dict) -> Section:
    """the report's last section: what run this is (everything here may differ between two runs)"""
    git = run.get("git")
    libs = run.get("libraries") or {}
    rows = [("piezostage", str(run.get("version", metrics.get("version", "")))),
            ("git commit", (git["commit"][:12] + (" (uncommitted changes)" if git.get("dirty") else ""))
             if isinstance(git, dict) and git.get("commit") else "not a git checkout"),
            ("command", run.get("command_line") or run.get("command", "")),
            ("started", str(run.get("started", ""))),
            ("machine", f"{run.get('cpu') or run.get('machine', '')}, {run.get('cpus', '?')} CPUs, "
                        f"{run.get('os', '')}".strip(", ")),
            ("Python, libraries", f"Python {run.get('python', '')}; " + ", ".join(f"{k} {v}" for k, v in libs.items())),
            ("parallel jobs", str(run.get("jobs", ""))),
            ("config", f"{(run.get('config') or {}).get('source', '')}" + (" (--quick)" if run.get("quick") else ""))]
    about = Table((), tuple(rows), left=2)
    tm = run.get("timings") or {}
    trows = [(k.removesuffix("_s").replace("_", " "), fmt(v)) for k, v in tm.items() if isinstance(v, (int, float))]
    trows += [(f"experiment {k}", fmt(v)) for k, v in (tm.get("experiment_s") or {}).items()]
    trows += [(f"design {k}", fmt(v.get("seconds"))) for k, v in (run.get("designs") or {}).items()
              if isinstance(v, dict) and v.get("seconds") is not None]
    times = Table(("phase", "wall time [s]"), tuple(trows), left=1, caption="Wall time per phase of this run.")
    seeds = run.get("seeds") or {}
    srows = [("study", str(seeds.get("study", ""))), ("identification", str(seeds.get("identification", "")))]
    srows += [(f"{k} phase", str(v)) for k, v in (seeds.get("phases") or {}).items()]
    srows += [(f"experiment {k}", str(v)) for k, v in (seeds.get("experiments") or {}).items()]
    blocks = (Side((about,), (times,)),
              Fold("Seeds", (Table(("seed of", "value"), tuple(srows), left=1,
                                   caption="The same config and seeds give the same results file for file."),)))
    return Section("provenance", "Provenance", blocks, role="provenance")


def study_fingerprint(folder) -> dict:
    """file name -> sha256 of every result file in ``folder`` (reports without their provenance
    part): two runs of the same study have equal fingerprints"""
    folder = Path(folder)
    out = {}
    for pattern in RESULT_FILES:
        for p in sorted(folder.glob(pattern)):
            data = p.read_bytes()
            if p.name in ("report.html", "report.md"):
                data = strip_provenance(data.decode("utf-8")).encode("utf-8")
            out[p.name] = hashlib.sha256(data).hexdigest()
    return out
