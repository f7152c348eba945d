"""`piezostage frf` and `piezostage analyze`: outputs, units, model overlay and bad input."""

import json

import numpy as np
import pytest

import piezostage as ps
from piezostage.cli import main
from piezostage.signals import FRFExcitation, multisine


@pytest.fixture(scope="module")
def twin_csv(tmp_path_factory):
    """a broadband twin record (bias ramp, hysteresis erasure, 6 periods of a 3 mV multisine)"""
    fs = 20e3
    ms = multisine(f_min=10, f_max=6000, rms=0.003, period=0.1, offset=2.0, phases="schroeder", crest_iterations=20, fs=fs)
    ex = FRFExcitation(ms, ramp=0.02, erase=0.8, erase_time=0.08, erase_frequency=300.0)
    res = ps.simulate(ps.digital_twin(), excitation=ex, duration=ex.start + 6 * 0.1, fs=fs, seed=4)
    path = tmp_path_factory.mktemp("rec") / "twin.csv"
    res.to_csv(path)
    return path


def test_frf_csv_units_resonances_and_model(twin_csv, tmp_path, capsys):
    out = tmp_path / "frf"
    assert main(["frf", str(twin_csv), "--input", "u_V", "--output", "y_um", "--model", "twin", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "[um/V]" in text and "h1-periodic" in text
    lines = (out / "frf.csv").read_text().splitlines()
    assert lines[0] == "f_Hz,mag_dB,phase_deg,coherence"
    d = np.loadtxt(out / "frf.csv", delimiter=",", skiprows=1)
    assert d[0, 0] == pytest.approx(10.0) and np.all(np.diff(d[:, 0]) > 0)
    # magnitude in the record's units: about 9-10 um/V static gain -> ~19.5 dB
    assert 18.5 < d[0, 1] < 21.0 and np.all((d[:, 3] >= 0) & (d[:, 3] <= 1))
    summ = json.loads((out / "resonances.json").read_text())
    f1 = summ["resonances"][0]
    model1 = summ["model"]["modes"][0]
    assert abs(f1["f_hz"] / model1["f_hz"] - 1) < 0.01 and abs(f1["zeta"] / model1["zeta"] - 1) < 0.15
    assert (out / "bode.png").stat().st_size > 20_000
    # the magnitude is in the record's own units: a column declared in nm gives the same numbers in nm/V
    out2 = tmp_path / "frf_nm"
    assert main(["frf", str(twin_csv), "--input", "u_V", "--output", "y_um", "--output-unit", "nm", "--out", str(out2)]) == 0
    d2 = np.loadtxt(out2 / "frf.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(d2, d, rtol=1e-9, atol=1e-9)
    assert json.loads((out2 / "resonances.json").read_text())["unit"] == "nm/V"


def test_frf_welch_and_lpm_on_a_non_periodic_record(tmp_path):
    rng = np.random.default_rng(0)
    u = 2.0 + 0.01 * rng.standard_normal(8000)
    res = ps.simulate(ps.digital_twin(), excitation=u, duration=0.4, seed=1)
    rec = tmp_path / "noise.csv"
    res.to_csv(rec)
    for method, tag in (("h1", "h1-welch"), ("lpm", "lpm")):
        out = tmp_path / method
        assert main(["frf", str(rec), "--input", "u_V", "--output", "y_um", "--method", method, "--skip", "0.05",
                     "--out", str(out)]) == 0
        assert json.loads((out / "resonances.json").read_text())["method"] == tag


@pytest.mark.parametrize("args, phrase", [
    (["--method", "h3"], "--method must be h1 or lpm"),
    (["--output", "nope"], "no output column 'nope'"),
    (["--output-unit", "pm"], "--output-unit must be one of"),
    (["--skip", "-1"], "--skip must be"),
])
def test_frf_bad_input_exits_2(twin_csv, tmp_path, capsys, args, phrase):
    base = {"--input": "u_V", "--output": "y_um", "--out": str(tmp_path / "o")}
    for k, v in zip(args[::2], args[1::2]):
        base[k] = v
    argv = ["frf", str(twin_csv)] + [x for kv in base.items() for x in kv]
    assert main(argv) == 2
    assert phrase in capsys.readouterr().err


def test_analyze_pid_on_the_twin(tmp_path, capsys):
    c = tmp_path / "pid.json"
    assert main(["design", "twin", "--family", "pid", "--out", str(c)]) == 0
    out = tmp_path / "an"
    assert main(["analyze", str(c), "twin", "--out", str(out), "--period", "0.2", "--periods", "4", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "linearised" in text and "measured" in text and "gain margin [dB]" in text
    doc = json.loads((out / "analysis.json").read_text())
    lin, meas = doc["linearised"], doc["measured"]
    assert lin["stable"] and lin["controller_exact"]
    assert abs(lin["gain_margin_db"] - meas["gain_margin_db"]) < 1.0
    assert abs(lin["phase_margin_deg"] - meas["phase_margin_deg"]) < 5.0
    assert (out / "loop.csv").read_text().splitlines()[0] == "f_Hz,L_mag_dB,L_phase_deg,S_mag_dB,T_mag_dB"
    for name in ("loop_bode.png", "loop_nyquist.png", "measured_loop.csv"):
        assert (out / name).stat().st_size > 1000


def test_analyze_identified_model_without_measurement(tmp_path, capsys):
    from piezostage.identification import IdentifiedModel

    m = IdentifiedModel(family="hfm", params=ps.StageParams(), dynamics="full", dt=5e-5, dead_time=3e-5,
                        noise_rms=2e-9)
    mp = tmp_path / "model.json"
    m.save(mp)
    c = tmp_path / "smc.json"
    assert main(["design", str(mp), "--family", "smc", "--out", str(c)]) == 0
    assert main(["analyze", str(c), str(mp), "--no-measure"]) == 0
    text = capsys.readouterr().out
    assert "smc at 20000 Hz on" in text and "measured" not in text.split("gain margin")[0].split("\n")[-1]
    assert main(["analyze", str(c), str(mp), "--nominal", "--no-measure"]) == 2
    assert "--nominal applies to the twin only" in capsys.readouterr().err
