"""``piezostage identify`` / ``predict``: outputs, and every bad input exits 2 with one message and
overwrites nothing."""

import json

import numpy as np
import pytest

from piezostage.cli import main


@pytest.fixture(scope="module")
def record(tmp_path_factory, shared_data):
    d = np.load(shared_data / "piezo" / "p885-dbo" / "p885_identification_1Hz.npz")
    folder = tmp_path_factory.mktemp("cli")
    u, y = d["u_V"][:1000], d["y_um"][:1000]
    t = np.arange(u.size) / 200.0
    p = folder / "rec.csv"
    p.write_text("t_s,u_V,y_um\n" + "\n".join(f"{a:.4f},{b:.6f},{c:.6f}" for a, b, c in zip(t, u, y)) + "\n")
    v = folder / "val.csv"
    uv, yv = d["u_V"][4000:5000], d["y_um"][4000:5000]
    v.write_text("t_s,u_V,y_um\n" + "\n".join(f"{a:.4f},{b:.6f},{c:.6f}" for a, b, c in zip(t, uv, yv)) + "\n")
    return folder, p, v


def _run(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def test_identify_and_predict(record, capsys):
    folder, rec, val = record
    mj = folder / "MODEL.json"
    rc, out, err = _run(capsys, "identify", rec, "--family", "hfm", "--input", "u_V", "--output", "y_um",
                        "--output-unit", "um", "--validate", val, "--out", mj, "--quiet")
    assert rc == 0, err
    assert "quasi-static" in out and "validation" in out and "RMSE [um]" in out and "g_u/k" in out
    assert "dead time: " in out and " us = " in out and " samples (whole samples)" in out
    d = json.loads(mj.read_text())
    assert d["family"] == "hfm" and d["dynamics"] == "quasi-static"
    assert d["input_limits"] == {"u_min": 0.0, "u_max": 7.5, "unit": "V"}
    assert d["dead_time_samples"] >= 1 and "offset_m" in d and d["noise_rms_m"] > 0
    assert d["parameters"]["k"]["unit"] == "N/m" and "validation" in d["metrics"]
    assert d["metrics"]["validation"]["rmse"] < 1e-6
    assert (folder / "MODEL.png").stat().st_size > 1000
    pc = folder / "PREDICTION.csv"
    rc, out, err = _run(capsys, "predict", mj, rec, "--input", "u_V", "--out", pc)
    assert rc == 0, err
    lines = pc.read_text().splitlines()
    assert lines[0] == "t_s,y_pred_um" and len(lines) == 1001
    pred = np.loadtxt(pc, delimiter=",", skiprows=1)
    meas = np.loadtxt(rec, delimiter=",", skiprows=1)
    assert np.sqrt(np.mean((pred[300:, 1] - meas[300:, 2]) ** 2)) < 1.5  # um, free run from rest
    rc, _, err = _run(capsys, "predict", mj, rec, "--input", "u_V", "--out", folder / "P2.csv", "--x0", "1e-6,0")
    assert rc == 0, err
    rc, _, err = _run(capsys, "predict", mj, rec, "--input", "u_V", "--out", folder / "P3.csv", "--x0", "1,2,3")
    assert rc == 2 and "x_m, z_m" in err


def test_prandtl_ishlinskii_and_linear_cli(record, capsys):
    folder, rec, _ = record
    for fam in ("prandtl-ishlinskii", "linear", "bouc-wen"):
        rc, out, err = _run(capsys, "identify", rec, "--family", fam, "--input", "u_V", "--output", "y_um",
                            "--output-unit", "um", "--out", folder / f"{fam}.json", "--quiet")
        assert rc == 0, err
        assert json.loads((folder / f"{fam}.json").read_text())["family"] == fam


def _bad_csv(folder, name, mutate):
    t = np.arange(600) / 200.0
    u = 1.8 - 1.8 * np.cos(2 * np.pi * t)
    rows = [[f"{a:.4f}", f"{b:.6f}", f"{12.5 * b:.6f}"] for a, b in zip(t, u)]
    header = mutate(rows) or "t_s,u_V,y_um"
    p = folder / name
    p.write_text(header + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    return p


def _nonnumeric(rows):
    rows[41][1] = "oops"


def _nonfinite(rows):
    rows[99][2] = "inf"


def _nonuniform(rows):
    for r in rows[300:]:
        r[0] = f"{float(r[0]) + 0.0025:.4f}"


def _short(rows):
    del rows[150:]


BAD = [
    ("missing", lambda rows: "t_s,volts,y_um", ["no input column 'u_V'", "columns found: t_s, volts, y_um"]),
    ("nonnumeric", _nonnumeric, ["not numeric at row 42", "'oops'"]),
    ("nonfinite", _nonfinite, ["non-finite sample at row 100"]),
    ("nonuniform", _nonuniform, ["not uniform", "row 301"]),
    ("short", _short, ["shorter than one period"]),
]


@pytest.mark.parametrize("name,mutate,words", BAD, ids=[b[0] for b in BAD])
def test_bad_records_exit_2_and_overwrite_nothing(tmp_path, capsys, name, mutate, words):
    rec = _bad_csv(tmp_path, f"{name}.csv", mutate)
    mj = tmp_path / "MODEL.json"
    mj.write_text("sentinel")
    (tmp_path / "MODEL.png").write_text("sentinel")
    rc, out, err = _run(capsys, "identify", rec, "--family", "linear", "--input", "u_V", "--output", "y_um",
                        "--out", mj, "--quiet")
    assert rc == 2
    assert "Traceback" not in err and err.startswith("error:")
    flat = " ".join(err.split())
    for w in words:
        assert w in flat, (w, err)
    assert mj.read_text() == "sentinel" and (tmp_path / "MODEL.png").read_text() == "sentinel"


def test_unknown_model_and_corrupt_model_file(record, tmp_path, capsys):
    _, rec, _ = record
    mj = tmp_path / "M.json"
    mj.write_text("sentinel")
    rc, _, err = _run(capsys, "identify", rec, "--family", "neural-net", "--input", "u_V", "--output", "y_um",
                      "--out", mj)
    assert rc == 2 and "--family must be one of" in err and "'neural-net'" in err and "hfm, bouc-wen" in err
    assert mj.read_text() == "sentinel"
    pc = tmp_path / "P.csv"
    pc.write_text("sentinel")
    for content in ("{not json", json.dumps({"format": "piezostage-identified-model", "version": 1, "family": "hfm"}),
                    json.dumps({"hello": 1})):
        bad = tmp_path / "bad.json"
        bad.write_text(content)
        rc, _, err = _run(capsys, "predict", bad, rec, "--input", "u_V", "--out", pc)
        assert rc == 2 and "model file" in err and "Traceback" not in err, err
        assert pc.read_text() == "sentinel"
    rc, _, err = _run(capsys, "predict", tmp_path / "absent.json", rec, "--input", "u_V", "--out", pc)
    assert rc == 2 and "does not exist" in " ".join(err.split())


def test_identify_auto_reports_every_candidate(record, capsys):
    folder, rec, _ = record
    mj = folder / "AUTO.json"
    rc, out, err = _run(capsys, "identify", rec, "--family", "auto", "--input", "u_V", "--output", "y_um",
                        "--output-unit", "um", "--out", mj, "--quiet")
    assert rc == 0, err
    d = json.loads(mj.read_text())
    sel = d["provenance"]["selection"]
    assert len(sel["candidates"]) == 10 and sum(r["selected"] for r in sel["candidates"]) == 1
    best = min((r for r in sel["candidates"] if "validation_rmse" in r), key=lambda r: r["validation_rmse"])
    assert best["selected"] and sel["selected"] == best["label"] and f"selected: {best['label']}" in out
    assert "held-out last" in out and "hfm + log creep (input)" in out
    assert d["family"] == best["family"] and (d["creep"] is not None) == bool(best["options"].get("creep"))


@pytest.mark.parametrize("args,msg", [(["--creep", "x"], "--creep must be"), (["--creep-drive", "y"], "--creep-drive"),
                                      (["--family", "auto", "--creep", "log"], "chosen by --family auto")])
def test_identify_bad_creep_options(record, capsys, args, msg):
    folder, rec, _ = record
    base = ["identify", rec, "--input", "u_V", "--output", "y_um", "--out", folder / "BAD.json", "--quiet"]
    if "--family" not in args:
        base += ["--family", "hfm"]
    rc, _, err = _run(capsys, *base, *args)
    assert rc == 2 and msg in err and not (folder / "BAD.json").exists()


@pytest.mark.parametrize("args,msg", [(["--input-hysteresis", "pi"], "--input-hysteresis must be none or play"),
                                      (["--input-hysteresis", "play", "--n-play", "9"], "--n-play must be 1 to 8"),
                                      (["--input-hysteresis", "play", "--family", "linear"], "needs --family hfm"),
                                      (["--input-hysteresis", "play", "--dynamics", "quasi-static"],
                                       "needs full dynamics")])
def test_identify_bad_input_hysteresis_options(record, capsys, args, msg):
    folder, rec, _ = record
    base = ["identify", rec, "--input", "u_V", "--output", "y_um", "--out", folder / "BAD.json", "--quiet"]
    if "--family" not in args:
        base += ["--family", "hfm"]
    rc, _, err = _run(capsys, *base, *args)
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1 and not (folder / "BAD.json").exists()
