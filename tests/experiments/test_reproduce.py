"""`piezostage reproduce`: the study end to end (--quick), its outputs, determinism and bad input."""

import contextlib
import io
import json
import time
from pathlib import Path

import pytest

from piezostage.cli import main
from piezostage.experiments import runner
from piezostage.experiments.config import default_config_path, load_config, parse_config

BASELINES = ("pid", "smc", "smc-pi")
RECORD_KEYS = ("experiment", "axis", "controller", "e_rms_permille", "e_max_permille", "e_rms_nm", "e_max_nm")


@pytest.fixture(scope="module")
def quick(quick_study):
    """the shared `reproduce --quick` run (tests/conftest.py)"""
    return quick_study


def _rec(metrics, experiment, controller, axis="x"):
    for r in metrics["experiments"]:
        if (r["experiment"], r["controller"], r["axis"]) == (experiment, controller, axis):
            return r
    raise KeyError((experiment, controller, axis))


def test_outputs_exist(quick):
    out = quick["out"]
    for name in ("report.html", "report.md", "metrics.json", "designs.json", "run.json", "comparison.svg",
                 "transient.svg", "identification-paper-sine.svg", "identification-paper-multi.svg", "tracking-multi.svg",
                 "control-multi.svg", "tracking-coupling-xyz.svg"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.glob(".*.tmp")), "temporary files left behind"
    for svg in out.glob("*.svg"):
        head = svg.read_bytes()[:400]
        assert head.startswith(b"<?xml") and b"<svg" in head, svg.name


def test_metrics_schema(quick):
    m = quick["metrics"]
    assert m["status"] == "complete" and m["quick"] is True
    recs = m["experiments"]
    assert isinstance(recs, list) and recs
    for r in recs:
        for k in RECORD_KEYS:
            assert k in r, (k, r)
        assert r["controller"] in ("aismc",) + BASELINES
        assert r["status"] == "ok", r
        for k in RECORD_KEYS[3:]:
            assert isinstance(r[k], float) and r[k] >= 0
        assert r["e_max_permille"] >= r["e_rms_permille"]
        assert r["tripped"] is False and r["trip_time_s"] is None, r  # never a false trip of the supervisor
        assert r["e_rms_permille"] == pytest.approx(r["e_rms_nm"] / r["range_um"])  # nm / (um * 1e3) * 1e3
    names = {r["experiment"] for r in recs}
    assert {"multi", "transient-lqr", "transient-fixed-time", "coupling-xyz"} <= names
    assert {r["axis"] for r in recs if r["experiment"] == "coupling-xyz"} == {"x", "y", "z"}
    assert [n for n in names if n.startswith("multi")] == ["multi"]
    # AISMC records carry the adaptive gain, baselines do not
    assert _rec(m, "multi", "aismc")["k_hat_mean"] > 0
    assert _rec(m, "multi", "pid")["k_hat_mean"] is None
    # transient test figures
    t = _rec(m, "transient-fixed-time", "aismc")
    assert {"e_1ms_nm", "e_2ms_nm", "e_3ms_nm", "e_5ms_nm", "settling_ms", "u_peak_V"} <= set(t)
    assert m["identification"]["design_model"] == "identified"


def test_multi_as_in_the_full_study_and_aismc_wins(quick):
    cfg = {e["name"]: e for e in quick["run"]["config"]["experiments"]}
    full = load_config().experiment("multi")
    assert cfg["multi"]["duration_s"] == 0.75 == full.duration
    assert cfg["multi"]["window_s"] == 0.5 == full.window
    assert cfg["multi"]["axes"] == ["x"]
    assert quick["run"]["config"]["design_model"] == "identified"
    m = quick["metrics"]
    ai = _rec(m, "multi", "aismc")
    best = min(_rec(m, "multi", c)["e_rms_permille"] for c in BASELINES)
    for c in BASELINES:
        b = _rec(m, "multi", c)
        assert ai["e_rms_permille"] < b["e_rms_permille"] and ai["e_max_permille"] < b["e_max_permille"], c
    assert ai["e_rms_permille"] <= 1.5
    assert best >= 3 * ai["e_rms_permille"]


def test_run_json_and_report(quick):
    run = quick["run"]
    assert run["version"] and run["quick"] is True
    assert set(run["seeds"]) >= {"study", "identification", "experiments"}
    assert run["seeds"]["experiments"]["multi"] == load_config().experiment("multi").seed
    # the phases' seeds are those the phases ran with (the robustness draws' seed is in its document too)
    assert set(run["seeds"]["phases"]) == {"design", "loops", "learning", "robustness"}
    assert run["seeds"]["phases"]["robustness"] == quick["metrics"]["robustness"]["seed"]
    assert run["timings"]["total_s"] > 0
    html = (quick["out"] / "report.html").read_text()
    assert html.count("data:image/svg+xml;base64,") == len(list(quick["out"].glob("*.svg")))
    assert "src='http" not in html and 'src="http' not in html and "<link" not in html
    assert "Finite-time transient test" in html and "multi" in html
    assert f"<td class='l'>robustness phase</td><td class='r'>{run['seeds']['phases']['robustness']}</td>" in html
    md = (quick["out"] / "report.md").read_text()
    assert "](comparison.svg)" in md and "| experiment | axis |" in md
    # the comparison table is printed at the end
    assert "multi" in quick["stdout"] and "aismc" in quick["stdout"] and "best baseline" in quick["stdout"]


def _tiny_config(**study):
    raw = {"study": {"name": "tiny", "controllers": ["aismc", "pid"], "design_model": "nominal", **study},
           "experiment": [
               {"name": "sine-50hz", "reference": {"kind": "sine", "frequency_hz": 50.0}, "duration_s": 0.06,
                "window_s": 0.04},
               {"name": "multi", "reference": {"kind": "multi"}, "duration_s": 0.1, "window_s": 0.05}]}
    return parse_config(raw)


def test_parallel_equals_serial_and_reruns_are_identical(tmp_path):
    cfg = _tiny_config()
    runner.run_study(cfg, tmp_path / "a", jobs=1, figures=False)
    runner.run_study(cfg, tmp_path / "b", jobs=2, figures=False)
    runner.run_study(cfg, tmp_path / "c", jobs=1, figures=False)
    a = (tmp_path / "a" / "metrics.json").read_bytes()
    assert a == (tmp_path / "b" / "metrics.json").read_bytes()
    assert a == (tmp_path / "c" / "metrics.json").read_bytes()
    other = _tiny_config(seed=7)
    runner.run_study(other, tmp_path / "d", jobs=1, figures=False)
    assert a != (tmp_path / "d" / "metrics.json").read_bytes()


def test_parallel_compare_design_model_equals_serial(tmp_path):
    """jobs = 2 designs the [compare] design_model controllers as tasks of their own, beside the fit:
    the entry is the serial one's, byte for byte, its designs in the serial order"""
    raw = {"study": {"name": "tiny", "controllers": ["aismc", "pid"], "design_model": "nominal"},
           "compare": {"design_model": "identified", "experiments": ["multi"]},
           "experiment": [
               {"name": "sine-50hz", "reference": {"kind": "sine", "frequency_hz": 50.0}, "duration_s": 0.06,
                "window_s": 0.04},
               {"name": "multi", "reference": {"kind": "multi"}, "duration_s": 0.1, "window_s": 0.05}]}
    cfg = parse_config(raw)
    runner.run_study(cfg, tmp_path / "a", jobs=1, figures=False)
    runner.run_study(cfg, tmp_path / "b", jobs=2, figures=False)
    a = (tmp_path / "a" / "metrics.json").read_bytes()
    assert a == (tmp_path / "b" / "metrics.json").read_bytes()
    entry = json.loads(a)["compare"]["design_model"]
    assert entry["design_model"] == "identified" and entry["experiments"] == ["multi"]
    assert [d.split(" ")[0] for d in entry["designs"]] == ["aismc", "pid"]
    assert {r["controller"] for r in entry["records"]} == {"aismc", "pid"}


def test_parallel_study_equals_serial_file_for_file(tmp_path):
    """jobs = 2 schedules the plant's design records, the designs, the loops and the experiments as
    their inputs are ready: every result file (figures and report included) is the serial one's"""
    from piezostage.reports.provenance import study_fingerprint

    cfg = _tiny_config(controllers=["aismc", "pid", "smc-pi"])
    a = runner.run_study(cfg, tmp_path / "a", jobs=1)
    b = runner.run_study(cfg, tmp_path / "b", jobs=2)
    assert study_fingerprint(a.out) == study_fingerprint(b.out)
    assert [Path(f).name for f in a.figures] == [Path(f).name for f in b.figures]
    assert {d["controller"] for d in b.designs.values()} == {"aismc", "pid", "smc-pi"}
    assert json.loads((b.out / "run.json").read_text())["jobs"] == 2


def test_interrupted_run_leaves_complete_files(tmp_path, monkeypatch):
    real = runner.run_experiment
    calls = []

    def interrupted(config, exp, *args, **kw):
        calls.append(exp.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(config, exp, *args, **kw)

    monkeypatch.setattr(runner, "run_experiment", interrupted)
    with pytest.raises(KeyboardInterrupt):
        runner.run_study(_tiny_config(), tmp_path, jobs=1, figures=False)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "partial"
    assert {r["experiment"] for r in m["experiments"]} == {"sine-50hz"}
    assert not list(tmp_path.glob(".*.tmp"))
    assert not (tmp_path / "report.html").exists()


# -- bad input: exit 2, one clear message, before any long work --------------------------------------
def _cli(*args):
    err = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["reproduce", *args])
    return rc, " ".join(err.getvalue().split()), time.perf_counter() - t0


def _config_file(tmp_path, old, new):
    text = default_config_path().read_text(encoding="utf-8")
    assert old in text
    p = tmp_path / "EXPERIMENTS.toml"
    p.write_text(text.replace(old, new, 1), encoding="utf-8")
    return p


@pytest.mark.parametrize("old, new, message", [
    ("seed = 0 ", "seeed = 0 ", "unknown key 'seeed' in [study]; allowed keys: name, fs_hz, substeps, seed"),
    ('controllers = ["aismc", "pid", "smc", "smc-pi"]', 'controllers = ["aismc", "pid", "lqr"]',
     "unknown controller 'lqr' in study.controllers; known controllers: aismc, pid, smc, smc-pi"),
    ('frequency_hz = 10.0, span_um = 20.0, bias_um = 10.0', 'frequency_hz = 10.0, span_um = 20.0, bias_um = 1.0',
     "experiment 'sine-10hz': the reference on axis x spans 1.00 to 21.00 um, outside the stage's reachable band"),
])
def test_bad_config_exits_2_before_work(tmp_path, old, new, message):
    cfg = _config_file(tmp_path, old, new)
    out = tmp_path / "out"
    rc, err, seconds = _cli("--config", str(cfg), "--out", str(out), "--quick")
    assert rc == 2
    assert err.startswith("error: ") and message in err
    assert "Traceback" not in err
    assert not out.exists()
    assert seconds < 10


def test_unwritable_output_folder_exits_2(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    rc, err, seconds = _cli("--quick", "--out", str(blocker / "results"))
    assert rc == 2 and "cannot create output folder" in err and "Traceback" not in err
    rc, err, _ = _cli("--quick", "--out", str(blocker))
    assert rc == 2 and "exists and is not a folder" in err and "a-file" in err
    assert seconds < 10


def test_bad_options_exit_2(tmp_path):
    rc, err, _ = _cli("--config", str(tmp_path / "missing.toml"))
    assert rc == 2 and "does not exist" in err
    rc, err, _ = _cli("--jobs", "0", "--out", str(tmp_path / "o"))
    assert rc == 2 and "--jobs" in err
