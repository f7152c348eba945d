"""`piezostage design` and `piezostage simulate --controller`: every controller from the twin and from
an identified model file, defaults at 10/20/50 kHz, closed-loop runs, and bad input (exit 2, one
message, no traceback)."""

import json
import subprocess
import sys

import numpy as np
import pytest

import piezostage as ps
from piezostage.cli import main
from piezostage.controllers.serialization import load_controller
from piezostage.identification import IdentifiedModel

KINDS = {"aismc": "AISMC", "pid": "PID", "smc": "SMC", "smc-pi": "SMCPI"}


def run(*args):
    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """an identified full-dynamics hfm model (the twin's nominal X axis with the twin's analogue lag)"""
    p = tmp_path_factory.mktemp("m") / "model.json"
    m = IdentifiedModel(family="hfm", params=ps.digital_twin().nominal_params("x"), dynamics="full", dt=5e-5,
                        dead_time=5e-5, noise_rms=2e-9)
    return m.save(p)


@pytest.mark.parametrize("kind", list(KINDS))
def test_design_twin_each_controller(tmp_path, kind, capsys):
    out = tmp_path / "c.json"
    assert run("design", "twin", "--family", kind, "--out", out) == 0
    printed = capsys.readouterr().out
    assert "sampling rate fs" in printed and "20000" in printed and f"wrote {out}" in printed
    c = load_controller(out)
    assert type(c).__name__ == KINDS[kind] and c.dt == pytest.approx(5e-5)
    d = json.loads(out.read_text())
    assert d["kind"] == kind and d["meta"]["model"].startswith("digital twin") and d["meta"]["summary"]
    if kind == "aismc":  # measured on the default uncertainty set (issue 10)
        rows = {r["name"]: r["value"] for r in d["meta"]["summary"]}
        assert rows["robustness set"].startswith("m=0.3:uniform,k=0.3:uniform")
        median, worst = (float(v) for v in rows["measured median / worst RMS over the set"].split(" / "))
        assert 0 < median <= worst
        assert any(n.startswith("stiffness deviation survived") for n in rows)


@pytest.mark.parametrize("fs", [10000, 20000, 50000])
@pytest.mark.parametrize("kind", list(KINDS))
def test_defaults_only_from_a_model_file(tmp_path, model_file, kind, fs):
    out = tmp_path / "c.json"
    assert run("design", model_file, "--family", kind, "--fs", fs, "--out", out) == 0
    c = load_controller(out)
    assert c.dt == pytest.approx(1.0 / fs)
    g = c.gains.smc if kind == "smc-pi" else c.gains
    if kind == "aismc":
        assert g.p_o / fs <= 1.0 and g.a / fs <= 0.3
    elif kind != "pid":
        assert g.observer_pole / fs <= 1.0 and g.layer_gain / fs == pytest.approx(0.1)


def test_design_options(tmp_path):
    out = tmp_path / "c.json"
    assert run("design", "twin", "--family", "aismc", "--mode", "fixed-time", "--bandwidth", "300", "--out", out) == 0
    g = load_controller(out).gains
    assert g.mode == "fixed-time" and g.f_n == pytest.approx(300.0)
    assert run("design", "twin", "--family", "smc", "--sign", "--bandwidth", "300", "--out", out) == 0
    g = load_controller(out).gains
    assert g.sign and g.surface_bandwidth == pytest.approx(300.0)
    assert run("design", "twin", "--family", "pid", "--bandwidth", "20", "--out", out) == 0
    assert load_controller(out).gains.ki < ps.PIDGains(fs=2e4, ki=1.7e7).ki
    assert run("design", "twin", "--family", "smc-pi", "--span", "10:30", "--out", out) == 0
    assert load_controller(out).gains.span == pytest.approx((10e-6, 30e-6))


@pytest.mark.parametrize("kind", ["aismc", "smc-pi"])
def test_simulate_closed_loop(tmp_path, kind, capsys):
    ctrl = tmp_path / "c.json"
    assert run("design", "twin", "--family", kind, "--out", ctrl) == 0
    capsys.readouterr()
    out = tmp_path / "o"
    assert run("simulate", "--controller", ctrl, "--reference", "multi", "--duration", "0.4", "--no-figure",
               "--out", out) == 0
    text = capsys.readouterr().out
    lines = (out / "simulation.csv").read_text().splitlines()
    assert lines[0] == "t_s,r_um,u_V,x_um,y_um"
    data = np.loadtxt(out / "simulation.csv", delimiter=",", skiprows=1)
    assert data.shape == (8000, 5)
    h = data[4000:]
    e_rms = np.sqrt(np.mean((h[:, 3] - h[:, 1]) ** 2)) / np.ptp(h[:, 1]) * 1000
    assert e_rms < (2.0 if kind == "aismc" else 10.0)
    assert "per mille" in text and "nm" in text and "last 0.2 s" in text
    assert f"{e_rms:.3g} per mille" in text
    # another reference, an explicit window and the open-loop columns unchanged
    assert run("simulate", "--controller", ctrl, "--reference", "sine:20", "--duration", "0.2", "--window", "0.1",
               "--no-figure", "--out", out) == 0
    assert "last 0.1 s" in capsys.readouterr().out
    assert run("simulate", "--excitation", "paper-sine", "--duration", "0.05", "--no-figure", "--out", out) == 0
    assert (out / "simulation.csv").read_text().splitlines()[0] == "t_s,u_V,x_um,y_um"


def _err(capsys):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return " ".join(err.split())


def test_bad_input_exits_2(tmp_path, model_file, capsys):
    out = tmp_path / "c.json"
    assert run("design", "twin", "--family", "lqg", "--out", out) == 2
    assert "--family must be one of" in _err(capsys)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "piezostage-model", "vers')
    assert run("design", bad, "--family", "aismc", "--out", out) == 2
    assert "corrupt model file" in _err(capsys)
    assert run("design", tmp_path / "nope.json", "--family", "pid", "--out", out) == 2
    assert "does not exist" in _err(capsys)
    qs = tmp_path / "qs.json"
    IdentifiedModel(family="hfm", params=ps.StageParams(), dynamics="quasi-static", dt=1e-3).save(qs)
    assert run("design", qs, "--family", "aismc", "--out", out) == 2
    assert "quasi-static" in _err(capsys)
    # forced designs that break the sampling rules: refused, with the rule and by how much
    assert run("design", model_file, "--family", "aismc", "--observer-pole-hz", "5000", "--out", out) == 2
    err = _err(capsys)
    assert "p_o*T_s" in err and "<= 1" in err and "%" in err
    assert run("design", "twin", "--family", "aismc", "--layer-gain", "8000", "--out", out) == 2
    err = _err(capsys)
    assert "a*T_s" in err and "<= 0.3" in err and "%" in err
    assert run("design", "twin", "--family", "smc", "--fs", "10000", "--bandwidth", "1000", "--out", out) == 2
    assert "p_o*T_s <= 1" in _err(capsys)
    assert run("design", "twin", "--family", "pid", "--mode", "fixed-time", "--out", out) == 2
    assert "--mode applies" in _err(capsys)
    assert run("design", "twin", "--family", "pid", "--fs", "500", "--out", out) == 2
    assert "--fs" in _err(capsys)
    assert run("design", "twin", "--family", "pid", "--robust", "k=0.3", "--out", out) == 2
    assert "--robust applies to --family aismc" in _err(capsys)
    assert run("design", "twin", "--family", "aismc", "--robust", "mass=0.3", "--out", out) == 2
    assert "unknown uncertain parameter" in _err(capsys)
    assert not out.exists()
    # simulate: bad controller file, bad reference, rate mismatch
    assert run("simulate", "--controller", bad, "--reference", "multi", "--out", tmp_path / "o") == 2
    assert "not valid JSON" in _err(capsys)
    assert run("design", "twin", "--family", "smc", "--out", out) == 0
    capsys.readouterr()
    assert run("simulate", "--controller", out, "--reference", "bogus:3", "--out", tmp_path / "o") == 2
    assert "unknown --reference" in _err(capsys)
    assert run("simulate", "--controller", out, "--reference", "sine:-1", "--out", tmp_path / "o") == 2
    assert "positive" in _err(capsys)
    assert run("simulate", "--controller", out, "--reference", "multi", "--fs", "10000", "--out", tmp_path / "o") == 2
    assert "designed for 20000 Hz" in _err(capsys)
    assert run("simulate", "--controller", out, "--out", tmp_path / "o") == 2
    assert "--reference" in _err(capsys)
    assert run("simulate", "--controller", out, "--excitation", "paper-sine", "--reference", "multi",
               "--out", tmp_path / "o") == 2
    assert "not both" in _err(capsys)


def test_design_error_from_a_fresh_process(tmp_path):
    p = subprocess.run([sys.executable, "-m", "piezostage.cli", "design", "twin", "--family", "aismc",
                        "--observer-pole-hz", "4000", "--out", str(tmp_path / "c.json")], capture_output=True, text=True)
    assert p.returncode == 2 and "p_o*T_s" in p.stderr and "Traceback" not in p.stderr


def test_design_as_written_writes_the_variant(tmp_path, capsys):
    """`design --as-written`: METHOD §3.8 as written (rule bandwidth, no lag terms, no stiffness estimate)"""
    out = tmp_path / "c.json"
    assert run("design", "twin", "--family", "aismc", "--as-written", "--out", out) == 0
    d = json.loads(out.read_text())
    g = d["gains"]
    assert g["variant"] == "as-written" and d["meta"]["command"]["as_written"] is True
    assert g["lag_compensation"] == 0.0 and g["layer_lag"] == 0.0 and g["k_adapt"] == 0.0
    assert g["f_n"] == pytest.approx(ps.design_aismc(ps.digital_twin(), variant="as-written").f_n)
    assert load_controller(out).gains.variant == "as-written"
    robust = tmp_path / "r.json"
    assert run("design", "twin", "--family", "aismc", "--out", robust) == 0
    assert json.loads(robust.read_text())["gains"]["variant"] == "robust"
    capsys.readouterr()
    assert run("design", "twin", "--family", "pid", "--as-written", "--out", tmp_path / "p.json") == 2
    assert "--as-written applies to --family aismc only" in capsys.readouterr().err
