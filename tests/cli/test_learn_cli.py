"""`piezostage learn`: feedforward.npz, trials.csv, metrics.json, learning.png; the error falls; the
feedforward replays with `simulate --feedforward`; bad input exits 2 with one line."""

import json

import numpy as np
import pytest

from piezostage.cli import main


@pytest.fixture(scope="module")
def pid_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("design") / "pid.json"
    assert main(["design", "twin", "--family", "pid", "--out", str(out)]) == 0
    return out


def test_learn_writes_and_replays(pid_file, tmp_path, capsys):
    out = tmp_path / "learn"
    assert main(["learn", "twin", "--controller", str(pid_file), "--reference", "raster:50,range=20", "--trials", "3",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rho =" in text and "trial   3" in text
    m = json.loads((out / "metrics.json").read_text())
    e = [row["e_rms_permille"] for row in m["trials"]]
    assert len(e) == 4 and e[-1] < e[0] / 10 and m["improvement_true"] > 10
    assert m["trials"][-1]["image_e_rms_permille"] < m["trials"][0]["image_e_rms_permille"] / 10
    head = (out / "trials.csv").read_text().splitlines()[0].split(",")
    assert "trial" in head and "e_rms_permille" in head and "image_trace_retrace_rms_nm" in head
    assert (out / "learning.png").read_bytes()[:4] == b"\x89PNG"
    with np.load(out / "feedforward.npz") as z:
        assert z["values"].shape == (400,) and float(z["fs"]) == 20e3 and str(z["adds_to"]) == "reference"
    sim = tmp_path / "sim"
    assert main(["simulate", "--controller", str(pid_file), "--reference", "raster:50,range=20", "--duration", "0.2",
                 "--feedforward", str(out / "feedforward.npz"), "--no-figure", "--out", str(sim)]) == 0
    assert "e_rms" in capsys.readouterr().out


def test_learn_voltage_with_secant(pid_file, tmp_path, capsys):
    """--adds-to u learns a voltage on the controller's output, --model-update secant refines the model"""
    out = tmp_path / "learn_u"
    assert main(["learn", "twin", "--controller", str(pid_file), "--reference", "sine:20", "--trials", "3",
                 "--adds-to", "u", "--model-update", "secant", "--quiet", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["options"]["adds_to"] == "u" and m["options"]["model_update"] == "secant"
    assert m["feedforward"]["adds_to"] == "u" and m["improvement_true"] > 10
    sim = tmp_path / "sim_u"
    assert main(["simulate", "--controller", str(pid_file), "--reference", "sine:20", "--duration", "0.2",
                 "--feedforward", str(out / "feedforward.npz"), "--no-figure", "--out", str(sim)]) == 0


@pytest.mark.parametrize("args, needle", [
    (["--reference", "step:10"], "period"),
    (["--reference", "multi", "--adds-to", "force"], "adds_to"),
    (["--reference", "multi", "--model-update", "secant", "--periods", "2"], "learning periods"),
    (["--reference", "multi", "--gain", "3"], "gain"),
    (["--reference", "multi", "--method", "magic"], "method"),
    (["--reference", "raster:50,lines=x"], "lines"),
])
def test_bad_input_exits_2(pid_file, tmp_path, capsys, args, needle):
    assert main(["learn", "twin", "--controller", str(pid_file), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_feedforward_needs_closed_loop(tmp_path, capsys):
    assert main(["simulate", "--excitation", "paper-sine", "--feedforward", str(tmp_path / "f.npz"),
                 "--out", str(tmp_path / "o")]) == 2
    assert "--feedforward needs" in capsys.readouterr().err


def test_design_purpose_learning_for_learn(tmp_path, capsys):
    """`design --purpose learning` writes the AISMC shaped for a learned feedforward; `learn` names the
    option when given a tracking AISMC; --purpose is an AISMC option only"""
    learning = tmp_path / "aismc_learning.json"
    assert main(["design", "twin", "--family", "aismc", "--purpose", "learning", "--bandwidth", "400",
                 "--out", str(learning)]) == 0
    d = json.loads(learning.read_text())
    assert d["gains"]["purpose"] == "learning" and d["gains"]["zeta"] == 0.85 and d["gains"]["f_n"] == 400.0
    assert d["meta"]["command"]["purpose"] == "learning"
    assert "robust, learning" in capsys.readouterr().out
    out = tmp_path / "learn"
    assert main(["learn", "twin", "--controller", str(learning), "--reference", "sine:20", "--trials", "1",
                 "--out", str(out)]) == 0
    assert "--purpose learning" not in capsys.readouterr().out
    tracking = tmp_path / "aismc.json"
    assert main(["design", "twin", "--family", "aismc", "--bandwidth", "400", "--out", str(tracking)]) == 0
    assert json.loads(tracking.read_text())["gains"]["purpose"] == "tracking"
    capsys.readouterr()
    assert main(["learn", "twin", "--controller", str(tracking), "--reference", "sine:20", "--trials", "1",
                 "--out", str(out)]) == 0
    assert "--purpose learning" in capsys.readouterr().out
    assert main(["design", "twin", "--family", "pid", "--purpose", "learning", "--out", str(tmp_path / "p.json")]) == 2
    assert "--purpose applies to --family aismc only" in capsys.readouterr().err
