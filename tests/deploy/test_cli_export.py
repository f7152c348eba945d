"""``piezostage export-c`` and ``piezostage run-twin`` (registered on a private app: cli.py is not touched)."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import typer

import piezostage as ps
from piezostage._cli import export as export_cli
from piezostage._cli.common import run_app
from piezostage.deploy import load_recording


@pytest.fixture(scope="module")
def app():
    a = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    export_cli.register(a)

    @a.callback()
    def _root():
        pass

    return a


@pytest.fixture(scope="module")
def controller_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("ctrl") / "aismc.json"
    ps.save_controller(ps.design_aismc(ps.digital_twin(), fs=10_000.0, auto=False), path)
    return path


def test_export_c(app, controller_file, tmp_path, capsys, c_compiler):
    out = tmp_path / "c"
    assert run_app(app, ["export-c", str(controller_file), "--out", str(out), "--name", "stage_x"]) == 0
    text = capsys.readouterr().out
    assert "stage_x_step(&st, y_m, r_m, r_dot, r_ddot)" in text and "cc -O2 -std=c99 -ffp-contract=off" in text
    assert "STAGE_X_MON_K_HAT" in text
    assert (out / "stage_x.h").is_file() and (out / "stage_x.c").is_file()
    # the printed compile line works
    r = subprocess.run([c_compiler, "-O2", "-std=c99", "-ffp-contract=off", "-Wall", "-Werror", "-c",
                        str(out / "stage_x.c"), "-o", str(tmp_path / "s.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("args, message", [
    (["export-c", "missing.json", "--out", "o"], "does not exist"),
    (["export-c", "{ctrl}", "--out", "o", "--name", "9lives"], "name must be a C identifier"),
    (["run-twin", "{ctrl}", "--duration", "-1"], "--duration must be"),
    (["run-twin", "{ctrl}", "--reference", "bogus"], "unknown --reference"),
    (["run-twin", "{ctrl}", "--out", "x.csv"], "--out must name a .npz"),
])
def test_bad_input_exits_2(app, controller_file, tmp_path, capsys, args, message, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = [a.replace("{ctrl}", str(controller_file)) for a in args]
    assert run_app(app, args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in " ".join(err.split())
    assert "Traceback" not in err


def test_not_a_controller_file(app, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{\"format\": \"something else\"}")
    assert run_app(app, ["export-c", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not a piezostage controller file" in " ".join(capsys.readouterr().err.split())


def test_run_twin_lockstep(app, controller_file, tmp_path, capsys):
    out = tmp_path / "rec.npz"
    assert run_app(app, ["run-twin", str(controller_file), "--lockstep", "--duration", "0.1", "--reference", "sine:20",
                         "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "lockstep run: 1000 periods at 10000 Hz" in text and "RMS error" in text
    rec = load_recording(out)
    assert rec.complete and rec.n_steps == 1000 and np.all(np.isfinite(rec.y))


def test_run_twin_safety_stop_exits_2(app, controller_file, capsys):
    assert run_app(app, ["run-twin", str(controller_file), "--lockstep", "--duration", "0.1", "--reference", "step:30",
                         "--y-max", "5"]) == 2
    assert "safety stop" in capsys.readouterr().err
