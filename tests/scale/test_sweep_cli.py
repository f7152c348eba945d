"""`piezostage sweep`: designs at every grid point, the same draws for each, files and exit codes."""

import csv

import pytest

from piezostage._cli import sweep as sweep_cli
from piezostage._cli.common import run_app


@pytest.fixture(scope="module")
def app(make_cli_app):
    return make_cli_app(sweep_cli.register)


def _args(out, *extra):
    return ["sweep", "twin", "--family", "pid", "--fs", "10000", "--reference", "sine:10", "--duration", "0.1",
            "--quiet", "--out", str(out), *extra]


def test_sweep_writes_one_row_per_point_and_names_the_best(app, tmp_path, capsys):
    out = tmp_path / "sw"
    code = run_app(app, _args(out, "--grid", "crossover=20,40,2000", "--spread", "m=0.1,k=0.1", "--draws", "3"))
    assert code == 0
    text = capsys.readouterr().out
    with open(out / "sweep.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["crossover"]) for r in rows] == [20.0, 40.0, 2000.0]
    # 2 kHz breaks the PID design rule: recorded, not fatal; the faster stable design tracks better
    assert [r["design_status"] for r in rows] == ["ok", "ok", "design_failed"]
    assert float(rows[1]["e_max_permille_q95"]) < float(rows[0]["e_max_permille_q95"])
    assert "best point by q95 of e_max_permille: 1 {'crossover': 40.0}" in text
    with open(out / "draws.csv") as fh:
        draws = list(csv.DictReader(fh))
    assert len(draws) == 3 * 3  # points x draws, the same draw indices for every point
    assert {r["draw"] for r in draws if r["point"] == "0"} == {r["draw"] for r in draws if r["point"] == "1"}
    # the study folder is protected: again without --resume is an error, with --resume it is complete
    assert run_app(app, _args(out, "--grid", "crossover=20,40,2000", "--spread", "m=0.1,k=0.1", "--draws", "3")) == 2
    assert run_app(app, _args(out, "--grid", "crossover=20,40,2000", "--spread", "m=0.1,k=0.1", "--draws", "3",
                              "--resume")) == 0


def test_parse_grid():
    assert sweep_cli.parse_grid(["bandwidth=300, 400", "mode=lqr,fixed-time"]) == {
        "bandwidth": [300.0, 400.0], "mode": ["lqr", "fixed-time"]}


@pytest.mark.parametrize("extra, needle", [
    (["--grid", "crossover"], "expected NAME=V1,V2"),
    (["--grid", "crossover=20,,40"], "comma-separated values"),
    (["--grid", "crossover=20", "--grid", "crossover=40"], "twice"),
    (["--grid", "crossover=inf"], "not a finite number"),
    (["--grid", "no_such_option=1"], "does not take ['no_such_option']"),
    (["--grid", "crossover=20", "--draws", "4"], "without --spread"),
    (["--grid", "crossover=20", "--statistic", "median"], "--statistic"),
    (["--grid", "crossover=20", "--metric", "e_avg"], "--metric"),
    (["--grid", "crossover=20", "--fs", "500"], "--fs"),
    (["--grid", "crossover=20", "--spread", "m=-1"], "--spread"),
])
def test_bad_input_exits_2_with_one_message(app, tmp_path, capsys, extra, needle):
    assert run_app(app, _args(tmp_path / "bad", *extra)) == 2
    err = capsys.readouterr().err
    assert needle in " ".join(err.split()) and "Traceback" not in err
