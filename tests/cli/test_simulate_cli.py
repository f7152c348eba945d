"""`piezostage simulate`: file formats, atomic replacement and bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from piezostage.cli import main
from piezostage.models import PARAM_UNITS


def run(*args):
    return main(list(args))


def test_csv_columns_params_and_figure(tmp_path):
    out = tmp_path / "o"
    assert run("simulate", "--excitation", "paper-sine", "--duration", "0.2", "--out", str(out)) == 0
    lines = (out / "simulation.csv").read_text().splitlines()
    assert lines[0] == "t_s,u_V,x_um,y_um"
    data = np.loadtxt(out / "simulation.csv", delimiter=",", skiprows=1)
    assert data.shape == (4000, 4)
    assert data[0, 0] == 0.0 and data[1, 0] == pytest.approx(5e-5)
    assert np.all(data[0, 1:] == 0.0)  # starts at rest
    assert 15 < data[:, 2].max() < 25  # um
    params = json.loads((out / "params.json").read_text())
    assert set(params) == set(PARAM_UNITS) and all(isinstance(v, float) for v in params.values())
    assert params["m"] == pytest.approx(0.15 * 1.05)  # the true (mismatched) plant was simulated
    assert (out / "hysteresis.png").stat().st_size > 10_000


def test_ideal_npz_no_figure_and_replace(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "simulation.npz").write_bytes(b"old")
    assert run("simulate", "--excitation", "paper-multi", "--ideal", "--axis", "y", "--duration", "0.1",
               "--fs", "10000", "--substeps", "5", "--format", "npz", "--no-figure", "--out", str(out)) == 0
    z = np.load(out / "simulation.npz")
    assert sorted(z.files) == sorted(["t_s", "u_V", "x_um", "y_um"]) and z["t_s"].shape == (1000,)
    np.testing.assert_array_equal(z["x_um"], z["y_um"])  # ideal: no noise, no lags
    assert not (out / "hysteresis.png").exists()
    assert json.loads((out / "params.json").read_text())["m"] == 0.15
    assert not list(out.glob(".*tmp"))


def test_payload_and_contact(tmp_path):
    runs = {}
    for name, extra in (("free", []), ("payload", ["--payload", "0.15"]), ("contact", ["--contact", "k=0.5,at=12"])):
        out = tmp_path / name
        assert run("simulate", "--excitation", "paper-sine", "--duration", "0.2", "--ideal", "--no-figure",
                   "--out", str(out), *extra) == 0
        runs[name] = np.loadtxt(out / "simulation.csv", delimiter=",", skiprows=1)[:, 2]
    assert json.loads((tmp_path / "payload" / "params.json").read_text())["m"] == pytest.approx(0.3)
    assert 0 < np.max(np.abs(runs["payload"] - runs["free"])) < 0.01 * np.ptp(runs["free"])  # quasi-static input
    # above 12 um the object (k_c = k / 2) takes a third of the free stroke beyond it
    free_top, top = runs["free"].max(), runs["contact"].max()
    assert top == pytest.approx(12 + (free_top - 12) / 1.5, rel=0.05)


@pytest.mark.parametrize("args,needle", [
    (["--excitation", "paper-sine", "--contact", "k=0.3"], "needs both k and at"),
    (["--excitation", "paper-sine", "--contact", "k=-1,at=3"], "k must be"),
    (["--excitation", "paper-sine", "--contact", "stiff=1"], "key=value pairs"),
    (["--excitation", "paper-sine", "--payload", "-1"], "--payload"),
    (["--excitation", "bogus"], "excitation"), (["--excitation", "paper-sine", "--axis", "w"], "axis"),
    (["--excitation", "paper-sine", "--fs", "-5"], "--fs"), (["--excitation", "paper-sine", "--fs", "nan"], "--fs"),
    (["--excitation", "paper-sine", "--fs", "500"], "--fs"), (["--excitation", "paper-sine", "--duration", "0"], "--duration"),
    (["--excitation", "paper-sine", "--duration", "inf"], "--duration"), ([], "excitation"),
])
def test_bad_input_exits_2_without_traceback(tmp_path, args, needle):
    p = subprocess.run([sys.executable, "-m", "piezostage.cli", "simulate", *args, "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr


def test_old_excitation_spelling_is_a_deprecated_alias(tmp_path, capsys):
    assert run("simulate", "--excitation", "seed-sine", "--duration", "0.01", "--ideal", "--no-figure", "--quiet",
               "--out", str(tmp_path / "old")) == 0
    err = capsys.readouterr().err
    assert "deprecated: --excitation seed-sine is now --excitation paper-sine" in err and len(err.splitlines()) == 1
    assert run("simulate", "--excitation", "paper-sine", "--duration", "0.01", "--ideal", "--no-figure", "--quiet",
               "--out", str(tmp_path / "new")) == 0
    assert capsys.readouterr().err == ""
    assert (tmp_path / "old" / "simulation.csv").read_text() == (tmp_path / "new" / "simulation.csv").read_text()


def test_unwritable_output(tmp_path):
    p = subprocess.run([sys.executable, "-m", "piezostage.cli", "simulate", "--excitation", "paper-sine",
                        "--out", "/proc/nope/x"], capture_output=True, text=True)
    assert p.returncode == 2 and "output folder" in p.stderr and "Traceback" not in p.stderr
