import csv
import json

import pytest

import piezostage as ps
from piezostage._cli import montecarlo
from piezostage._cli.common import run_app


@pytest.fixture(scope="module")
def app(make_cli_app):
    return make_cli_app(montecarlo.register)


@pytest.fixture(scope="module")
def ctrl_file(tmp_path_factory, aismc):
    return str(ps.save_controller(aismc, tmp_path_factory.mktemp("c") / "ctrl.json"))


def _args(ctrl, out, *extra):
    return ["monte-carlo", "--controller", ctrl, "--reference", "multi", "--draws", "5", "--duration", "0.05",
            "--spread", "m=0.1,k=0.1,beta0=0.2:uniform", "--chunk-draws", "2", "--quiet", "--out", str(out), *extra]


def test_cli_writes_the_study(app, ctrl_file, tmp_path, capsys):
    out = tmp_path / "mc"
    assert run_app(app, _args(ctrl_file, out)) == 0
    text = capsys.readouterr().out
    assert "5 of 5 draws ran to the end" in text and "e_max [per mille]" in text
    assert "miss the tolerance e_max <= 10 per mille" in text and "failed-run probability 0 (95 % CI 0 to" in text
    with open(out / "draws.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5 and {"m_kg", "k_N_per_m", "beta0_N_per_m", "e_rms_permille"} <= set(rows[0])
    assert json.loads((out / "summary.json").read_text())["summary"]["n_draws"] == 5
    assert (out / "monte-carlo.png").stat().st_size > 1000
    # the same study again needs --resume (then nothing is recomputed) or --overwrite
    assert run_app(app, _args(ctrl_file, out)) == 2
    assert "--resume" in capsys.readouterr().err
    assert run_app(app, _args(ctrl_file, out, "--resume", "--no-figure")) == 0
    assert run_app(app, _args(ctrl_file, out, "--overwrite", "--no-figure", "--seed", "1")) == 0


@pytest.mark.parametrize("extra, words", [
    (["--spread", "mass=0.1"], ["--spread", "mass"]),
    (["--spread", "m=abc"], ["NAME=VALUE"]),
    (["--reference", "wobble"], ["unknown --reference"]),
    (["--draws", "0"], ["--draws"]),
    (["--duration", "-1"], ["--duration"]),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], ["--workers"]),
    (["--window", "5"], ["window"]),
    (["--tolerance", "0"], ["--tolerance", "positive"]),
    (["--tolerance", "nan"], ["--tolerance", "nan"]),
])
def test_cli_bad_input_exit_2_with_one_paragraph(app, ctrl_file, tmp_path, capsys, extra, words):
    assert run_app(app, _args(ctrl_file, tmp_path / "o", *extra)) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "Traceback" not in err
    for w in words:
        assert w in err


def test_cli_missing_controller_file(app, tmp_path, capsys):
    assert run_app(app, _args(str(tmp_path / "none.json"), tmp_path / "o")) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_tolerance_changes_the_summary_not_the_draws(app, ctrl_file, tmp_path, capsys):
    out = tmp_path / "mc"
    assert run_app(app, _args(ctrl_file, out, "--no-figure", "--tolerance", "1e-6")) == 0
    assert "5 of 5 draws miss the tolerance e_max <= 1e-06 per mille" in capsys.readouterr().out
    first = (out / "draws.csv").read_bytes()
    t = json.loads((out / "summary.json").read_text())["summary"]["tolerance"]
    assert t["n_exceeding"] == 5 and t["exceedance_probability"]["ci95"][1] == 1.0
    assert run_app(app, _args(ctrl_file, out, "--no-figure", "--resume", "--tolerance", "1e6")) == 0
    assert "0 of 5 draws miss the tolerance" in capsys.readouterr().out
    assert (out / "draws.csv").read_bytes() == first
