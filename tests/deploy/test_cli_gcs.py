"""``piezostage serve-gcs`` (a subprocess PIPython connects to) and ``identify --device``."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import piezostage as ps
from piezostage import io as pio
from piezostage.cli import main
from piezostage.deploy import pi
from runenv import default_sigint, python_env

pipython = pytest.importorskip("pipython")
from pipython import GCSDevice  # noqa: E402
from pipython.pidevice.interfaces.pisocket import PISocket  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
FS = 20_000.0


def _read_port(proc, timeout=300.0) -> int:
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"serve-gcs exited with {proc.returncode}: {proc.stderr.read()[-2000:]}")
        if sel.select(timeout=1.0):
            line = proc.stdout.readline()
            if line.startswith("port "):
                return int(line.split()[1])
    raise AssertionError("serve-gcs printed no port")


def test_serve_gcs_subprocess_serves_pipython(twin):
    """the command itself: a trial through it is the twin's record; PIPython's servo, move, on target"""
    env = python_env()
    proc = subprocess.Popen([sys.executable, "-m", "piezostage.cli", "serve-gcs", "--port", "0", "--lockstep"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO,
                            preexec_fn=default_sigint)
    try:
        port = _read_port(proc)
        with pi.PIStage(f"pi://127.0.0.1:{port}", axis="1", timeout=600.0) as stage:   # from rest: lockstep, no time yet
            trial = stage.run_trial(ps.paper_multi(), duration=0.1)
        # the wave table as the controller received it: PIPython writes floats with format '.12g'
        table = np.array([float(format(v, ".12g")) for v in ps.paper_multi()(np.arange(2000) / FS)])
        sim = ps.simulate(twin, duration=0.1, fs=FS, axis=("x", "y", "z"), seed=0,
                          excitation={"x": table, "y": 0.0, "z": 0.0})
        np.testing.assert_array_equal(trial.u, sim.u[:, 0])
        np.testing.assert_array_equal(trial.y, sim.y[:, 0] * 1e6 * 1e-6)
        dev = GCSDevice(gateway=PISocket("127.0.0.1", port))
        try:
            assert dev.qIDN().startswith("piezostage")
            dev.SVO("2", True)
            dev.MOV("2", 33.0)
            while not dev.qONT("2")["2"]:
                time.sleep(0.01)
            assert abs(dev.qPOS("2")["2"] - 33.0) < 0.05
        finally:
            pi.close_device(dev)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    assert proc.returncode == 0, err[-2000:]
    assert "stopped at t =" in err and "3 client(s)" in err   # PIStage: its probe, its connection; PIPython


def test_identify_device_gives_the_model_of_the_twin_record_file(server, fresh, twin, tmp_path, capsys):
    """the same model from the virtual controller as from the equivalent twin record on file"""
    url = f"pi://127.0.0.1:{server.port}"
    fit = ["--family", "hfm", "--dynamics", "quasi-static", "--output-unit", "um", "--quiet"]
    assert main(["identify", "--device", url, "--axis", "1", "--excitation", "paper-multi", "--duration", "0.25",
                 "--timeout", "600", *fit, "--out", str(tmp_path / "dev.json")]) == 0
    out = capsys.readouterr().out
    assert "recorded 5000 samples at 20000 Hz" in out and (tmp_path / "dev.record.txt").is_file()
    # the twin's record of the same excitation (the three coupled axes, from rest, seed 0; the wave
    # points as the controller received them: PIPython sends 12 significant digits)
    np.testing.assert_allclose(fresh.tables[0], ps.paper_multi()(np.arange(5000) / FS), rtol=1e-11)
    sim = ps.simulate(twin, duration=0.25, fs=FS, axis=("x", "y", "z"), seed=0,
                      excitation={"x": fresh.tables[0], "y": 0.0, "z": 0.0})
    pio.write_npz(tmp_path / "twin.npz", {"u_V": sim.u[:, 0], "y_um": sim.y[:, 0] * 1e6, "fs": np.float64(FS)})
    assert main(["identify", str(tmp_path / "twin.npz"), "--input", "u_V", "--output", "y_um", *fit,
                 "--out", str(tmp_path / "file.json")]) == 0
    dev, file = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("dev", "file"))
    assert dev["parameters"] == file["parameters"] and dev["metrics"] == file["metrics"]
    # and the saved device record identifies to the same model again
    assert main(["identify", str(tmp_path / "dev.record.txt"), "--input", "u_V", "--output", "y_um", *fit,
                 "--out", str(tmp_path / "again.json")]) == 0
    assert json.loads((tmp_path / "again.json").read_text())["parameters"] == file["parameters"]


def test_identify_device_mistakes(server, tmp_path, capsys):
    url = f"pi://127.0.0.1:{server.port}"
    base = ["identify", "--family", "linear", "--out", str(tmp_path / "m.json")]
    assert main([*base, "--device", url, "rec.csv"]) == 2
    assert "--device records its own input and output" in capsys.readouterr().err
    assert main(base) == 2
    assert "or --device pi://HOST:PORT" in capsys.readouterr().err
    assert main([*base, "--device", url, "--axis", "7"]) == 2
    assert "no axis '7'" in capsys.readouterr().err
    assert main([*base, "--device", url, "--excitation", "chirp"]) == 2
    assert "unknown excitation 'chirp'" in capsys.readouterr().err
    assert main([*base, "--device", "192.168.0.10"]) == 2
    assert "pi://HOST[:PORT]" in capsys.readouterr().err


def test_serve_gcs_mistakes(capsys, tmp_path):
    assert main(["serve-gcs", "--port", "70000"]) == 2
    assert "--port must be within 0..65535" in capsys.readouterr().err
    assert main(["serve-gcs", "--controller", str(tmp_path / "nope.json")]) == 2
    assert "--controller: no such CONTROLLER.json file" in capsys.readouterr().err   # more in tests/cli/test_renamed_options.py
