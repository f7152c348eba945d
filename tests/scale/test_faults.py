"""Faults of a distributed study: a Dask worker process killed mid-study (the study completes, every
draw bitwise equal to the local run), and the client itself killed (``monte-carlo --resume`` gives the
same files as an uninterrupted run)."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import piezostage as ps
from piezostage.scale import Uncertainty, monte_carlo
from runenv import python_env

distributed = pytest.importorskip("distributed")

# long enough (~0.2 s of work per one-draw chunk) that a worker still has a chunk in hand when the first
# chunk comes back, and the client is still running when its second chunk file appears; the workers load
# the cached compiled loop (a pickled controller keeps its built-in kernel), so this is what decides
DURATION = 4.0
UNC = Uncertainty({"m": 0.1, "k": 0.1, "beta0": 0.2})
DRAWS = 6


@pytest.fixture(scope="module")
def cluster():
    """two worker processes (each restarted by its nanny when it dies)"""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as c:
        with distributed.Client(c) as client:
            yield c, client


@pytest.fixture(scope="module")
def local(aismc, reference):
    return monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=DRAWS, seed=5, chunk_draws=1)


def _same(a, b):
    assert np.array_equal(a.draw, b.draw) and np.array_equal(a.status, b.status)
    for k in a.metrics:
        assert np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True), k
    for k in a.params:
        assert np.array_equal(a.params[k], b.params[k]), k


@pytest.mark.slow
def test_a_worker_killed_mid_study_changes_no_draw(cluster, local, aismc, reference):
    _, client = cluster
    killed = []

    def kill_a_busy_worker(done, total):
        if killed or done == 0:
            return
        pids = client.run(os.getpid)                      # worker address -> pid
        busy = [w for w, keys in client.processing().items() if keys and w in pids]
        victim = (busy or sorted(pids))[0]
        os.kill(pids[victim], signal.SIGKILL)
        killed.append((victim, pids[victim], bool(busy)))

    res = monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=DRAWS, seed=5, chunk_draws=1,
                      backend=client, progress=kill_a_busy_worker)
    assert killed, "no worker was killed"
    assert killed[0][2], "the killed worker had no draws in hand"
    _same(local, res)
    assert killed[0][1] not in client.run(os.getpid).values()   # the study finished without that process


@pytest.mark.slow
def test_a_killed_client_resumes_to_the_same_files(cluster, local, aismc, tmp_path, capsys):
    c, _ = cluster
    ctrl = ps.save_controller(aismc, tmp_path / "ctrl.json")
    args = ["monte-carlo", "--controller", str(ctrl), "--reference", "multi", "--draws", str(DRAWS), "--seed", "5",
            "--duration", str(DURATION), "--spread", "m=0.1,k=0.1,beta0=0.2", "--chunk-draws", "1", "--quiet",
            "--no-figure"]
    from piezostage.cli import main

    ref = tmp_path / "reference"
    assert main([*args, "--out", str(ref)]) == 0
    out = tmp_path / "study"
    proc = subprocess.Popen([sys.executable, "-m", "piezostage.cli", *args, "--out", str(out), "--scheduler",
                             c.scheduler_address], env=python_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 900
        while len(list(out.glob("chunks/*.npz"))) < 2:
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            assert time.monotonic() < deadline, "the study wrote no chunk"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    kept = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in (out / "chunks").glob("*.npz")}
    n_done = len(kept)
    assert 2 <= n_done < DRAWS and not (out / "draws.csv").exists()   # killed mid-study
    capsys.readouterr()
    assert main([*args, "--out", str(out)]) == 2                       # a study is there: resume or overwrite
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--out", str(out), "--resume"]) == 0
    for name in ("draws.csv", "summary.json"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    # the resume ran only the missing draws: the killed run's chunks are the ones read, untouched
    assert {n: (out / "chunks" / n).stat().st_mtime_ns for n in kept} == {n: m for n, (m, _) in kept.items()}
    assert all((out / "chunks" / n).read_bytes() == b for n, (_, b) in kept.items())
    assert len(list((out / "chunks").glob("*.npz"))) == DRAWS
    assert not list(out.rglob(".*.tmp"))
