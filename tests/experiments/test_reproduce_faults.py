"""`piezostage reproduce --jobs 2` stopped mid-run (Ctrl-C to its process group, or SIGKILL of the main
process alone): no half-written file is ever visible in --out, no worker outlives the run, and a
rerun writes the same study, file for file, as an uninterrupted run. A second run on the same folder
refuses while the first holds it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from piezostage import io as pio
from piezostage.cli import main
from piezostage.reports.provenance import study_fingerprint
from runenv import default_sigint, hold_folder, python_env


#: a small suite: three experiments for two processes, so a kill lands while workers run
TOML = """
[study]
name = "faults"
controllers = ["aismc", "pid"]
design_model = "nominal"

[[experiment]]
name = "multi"
duration_s = 0.06
window_s = 0.03
[experiment.reference]
kind = "multi"

[[experiment]]
name = "step"
duration_s = 0.03
window_s = 0.01
[experiment.reference]
kind = "transient"

[[experiment]]
name = "sine"
duration_s = 0.05
window_s = 0.02
[experiment.reference]
kind = "sine"
frequency_hz = 10.0
"""


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """the config file and the fingerprint of its uninterrupted run"""
    folder = tmp_path_factory.mktemp("faults")
    cfg = folder / "suite.toml"
    cfg.write_text(TOML, encoding="utf-8")
    ref = folder / "reference"
    assert main(["reproduce", "--config", str(cfg), "--out", str(ref), "--quiet"]) == 0
    fp = study_fingerprint(ref)
    assert {"metrics.json", "report.html", "tracking-multi.svg", "tracking-sine.svg", "transient.svg"} <= set(fp)
    return cfg, fp


def _incomplete(folder: Path) -> list[str]:
    """the visible files of ``folder`` that are not complete (a JSON that does not parse, an SVG or
    report that does not end as the writer ends it)"""
    bad = []
    for f in folder.iterdir():
        if f.name.startswith(".") or not f.is_file():
            continue
        try:
            data = f.read_bytes()
        except FileNotFoundError:  # replaced between the listing and the read
            continue
        ok = {".json": lambda d: json.loads(d) is not None, ".svg": lambda d: d.rstrip().endswith(b"</svg>"),
              ".html": lambda d: d.rstrip().endswith(b"</html>"), ".md": lambda d: len(d) > 0}.get(f.suffix)
        try:
            if ok is not None and not ok(data):
                bad.append(f.name)
        except ValueError:
            bad.append(f.name)
    return bad


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    kids.append(int(d.name))
            except (OSError, ValueError, IndexError):
                pass
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start(cfg: Path, out: Path) -> subprocess.Popen:
    env = python_env()
    return subprocess.Popen([sys.executable, "-m", "piezostage.cli", "reproduce", "--config", str(cfg), "--jobs", "2",
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True, preexec_fn=default_sigint)


def _run_until_first_experiment(proc: subprocess.Popen, out: Path) -> list[int]:
    """watch --out until the first experiment's figure appears; every visible file is complete at
    every look; returns the pids of the run's workers"""
    deadline = time.monotonic() + 1200
    workers = []
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        if out.is_dir():
            assert _incomplete(out) == []
            workers = _children(proc.pid) or workers
            if any(out.glob("tracking-*.svg")):
                return workers
        time.sleep(0.02)
    raise AssertionError("the run wrote no experiment figure")


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", ["ctrl-c", "kill-9"])
def test_an_interrupted_parallel_run_reruns_to_the_same_study(suite, tmp_path, how):
    cfg, reference = suite
    out = tmp_path / "results"
    proc = _start(cfg, out)
    try:
        workers = _run_until_first_experiment(proc, out)
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)       # what a terminal's Ctrl-C does: the whole process group
        else:
            os.kill(proc.pid, signal.SIGKILL)        # the main process alone (the OOM killer, kill -9 PID)
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if how == "ctrl-c":
        assert proc.returncode == 130 and "Traceback" not in err
        assert err.strip().splitlines() == ["interrupted: the files already written are complete; run the command "
                                            "again to redo it"]
    else:
        assert proc.returncode == -signal.SIGKILL
    assert workers, "the run had no worker processes"
    deadline = time.monotonic() + 120
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "a worker outlived its run"
    assert _incomplete(out) == []
    assert not (out / "report.html").exists()   # it was stopped mid-run: the report is written last
    # the rerun (same command, no flag) takes the folder over and writes the uninterrupted study
    assert main(["reproduce", "--config", str(cfg), "--jobs", "2", "--out", str(out), "--quiet"]) == 0
    assert study_fingerprint(out) == reference
    assert sorted(f.name for f in out.iterdir() if f.name.startswith(".")) == [pio.LOCK_NAME]


def test_a_second_run_on_a_held_folder_refuses_and_leaves_it_alone(suite, tmp_path, capsys):
    cfg, _ = suite
    out = tmp_path / "results"
    out.mkdir()
    (out / "metrics.json").write_text('{"old": true}\n')
    holder = hold_folder(out)
    try:
        assert main(["reproduce", "--config", str(cfg), "--jobs", "2", "--out", str(out), "--quiet"]) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert "in use by another piezostage run" in line and f"pid {holder.pid}" in line
        assert sorted(f.name for f in out.iterdir()) == [pio.LOCK_NAME, "metrics.json"]
        assert (out / "metrics.json").read_text() == '{"old": true}\n'
    finally:
        holder.stdin.close()
        holder.wait(timeout=120)
