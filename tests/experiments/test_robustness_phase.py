"""The study's robustness phase and the report's Robustness section (issue 10)."""

import numpy as np
import pytest

import piezostage as ps
from piezostage.simulation.metrics import contact_metrics
from piezostage.experiments.robustness import guaranteed_region, robustness_phase
from piezostage.reports.document import Section, Table
from piezostage.reports.report import build_document
from piezostage.reports.robustness_figures import payload_points, payload_sweep_figure, robustness_cdf_figure

UNC = "m=0.3:uniform,k=0.3:uniform"


@pytest.fixture(scope="module")
def phase():
    twin = ps.digital_twin()
    pid = ps.design_pid(twin)
    return robustness_phase({"pid": pid, "pid-again": pid, "smc": None}, twin, uncertainty=UNC, draws=6, seed=3)


def test_every_controller_meets_the_same_plants(phase):
    a, b = phase["controllers"]["pid"], phase["controllers"]["pid-again"]
    assert len(a["e_rms_permille"]) == 6 and a["e_rms_permille"] == b["e_rms_permille"]  # same plants, same noise
    vals = np.array([v for v in a["e_rms_permille"] if v is not None])
    assert a["median"] == pytest.approx(np.median(vals)) and a["worst"] == pytest.approx(vals.max())
    assert a["worst"] > a["median"] > 0  # the draws differ
    assert phase["controllers"]["smc"] == {"error": "design failed"}
    assert (phase["uncertainty"], phase["draws"], phase["seed"]) == (UNC, 6, 3)


def test_another_seed_draws_other_plants():
    twin = ps.digital_twin()
    pid = ps.design_pid(twin)
    one = robustness_phase({"pid": pid}, twin, uncertainty=UNC, draws=3, seed=3)
    two = robustness_phase({"pid": pid}, twin, uncertainty=UNC, draws=3, seed=4)
    assert one["controllers"]["pid"]["e_rms_permille"] != two["controllers"]["pid"]["e_rms_permille"]


def test_guaranteed_region_hook():
    class Gains:
        guaranteed_region = {"k_range": (0.7, 1.3), "m_max": 2.0}

    assert guaranteed_region(Gains()) == {"k_range": (0.7, 1.3), "m_max": 2.0}
    assert guaranteed_region(object()) is None


def test_contact_metrics():
    t = np.arange(100) * 1e-3
    r = np.linspace(10e-6, 30e-6, 100)
    x = r + np.where(r > 20e-6, 40e-9, 0.0)
    m = contact_metrics(t, r, x, t_start=0.0, x_contact=20e-6)
    assert m["contact_fraction"] == pytest.approx(0.5, abs=0.02) and m["contact_engagements"] == 1
    assert m["contact_rms_permille"] == pytest.approx(40e-9 / 20e-6 * 1e3, rel=1e-6)
    none = contact_metrics(t, r, r, t_start=0.0, x_contact=50e-6)
    assert none["contact_fraction"] == 0.0 and none["contact_rms_permille"] is None


def _rec(experiment, controller, rms, **extra):
    return {"experiment": experiment, "axis": "x", "controller": controller, "status": "ok", "e_rms_permille": rms,
            "e_max_permille": 2 * rms, "e_rms_nm": 20 * rms, "e_max_nm": 40 * rms, **extra}


def _docs(phase):
    recs = [_rec("payload-x1", "aismc", 0.6), _rec("payload-x1", "pid", 20.0),
            _rec("payload-x2", "aismc", 0.9, mass_factor=2.0, payload_kg=0.15),
            _rec("payload-x2", "pid", 25.0, mass_factor=2.0, payload_kg=0.15),
            _rec("grip-release", "aismc", 0.7, contact_fraction=0.4, contact_engagements=1, contact_rms_permille=1.1,
                 contact_max_permille=3.0),
            _rec("grip-release", "pid", 9.0, contact_fraction=0.4, contact_engagements=1, contact_rms_permille=12.0,
                 contact_max_permille=30.0)]
    rb = dict(phase)
    rb["controllers"] = {"aismc": dict(phase["controllers"]["pid"], guaranteed_region={"stiffness": "0.7 to 1.3 k"}),
                         "pid": phase["controllers"]["pid"]}
    metrics = {"version": "0", "suite": "t", "quick": False, "status": "complete", "experiments": recs,
               "robustness": rb}
    run = {"config": {"experiments": [{"name": "grip-release", "reference": {"kind": "sine"},
                                       "realism": {"contact_stiffness": 0.3, "contact_position": 22e-6}}]}}
    return metrics, run


def _walk(blocks):
    for b in blocks:
        yield b
        yield from _walk(getattr(b, "blocks", ()) or ())
        for part in ("main", "side"):
            yield from _walk(getattr(b, part, ()) or ())


def test_report_section_from_the_metrics(phase, tmp_path):
    metrics, run = _docs(phase)
    figs = [robustness_cdf_figure(metrics["robustness"], tmp_path / "robustness-cdf.svg").name,
            payload_sweep_figure(metrics["experiments"], tmp_path / "payload-sweep.svg").name]
    d = build_document(tmp_path, metrics=metrics, run=run, figures=figs)
    summary = " ".join(d.lead[0].blocks[0].items)
    worst = metrics["robustness"]["controllers"]["aismc"]["worst"]
    assert "**Robustness** over 6 uncertain plants" in summary and f"{worst:.3g}" in summary
    assert "up to ×2 the moving mass" in summary and "goes from 0.6 ‰ (×1) to 0.9 ‰" in summary
    assert "1.1 ‰ RMS error over the contact phase (40 % of the window)" in summary
    secs = {b.id: b for b in _walk(d.sections) if isinstance(b, Section)}
    assert {"robustness", "robust-distribution", "robust-payload", "robust-grip-release", "robust-region"} <= set(secs)
    tables = [b for b in _walk(secs["robust-payload"].blocks) if isinstance(b, Table)]
    assert tables[0].header == ("controller", "×1", "×2") and tables[0].rows[0][1:] == ("0.6", "0.9")
    # each part has its one-line reading, the summary's sentence (the payload's names the baseline it hurts most)
    readings = {k: [b.text for b in _walk(secs[k].blocks) if getattr(b, "role", "") == "reading"]
                for k in ("robust-distribution", "robust-payload", "robust-grip-release")}
    assert readings["robust-distribution"][0].startswith("Robustness over 6 uncertain plants")
    assert readings["robust-payload"][0].endswith("hurts most, PID + FF (B1), goes from 20 to 25 ‰ (1.25×) at ×2.")
    assert "1.1 ‰ RMS error over the contact phase" in readings["robust-grip-release"][0]
    region = [b for b in _walk(secs["robust-region"].blocks) if isinstance(b, Table)]
    assert region and region[0].rows == (("stiffness", "0.7 to 1.3 k"),)


def test_payload_points_default_to_no_payload():
    pts = payload_points([_rec("payload-x1", "aismc", 0.6), _rec("payload-x1.5", "aismc", 0.7, mass_factor=1.5),
                          _rec("multi", "aismc", 0.5), dict(_rec("payload-x2", "aismc", 0.0, mass_factor=2.0),
                                                            status="failed")])
    assert pts == {"aismc": [(1.0, 0.6, 1.2), (1.5, 0.7, 1.4), (2.0, None, None)]}


def test_guaranteed_region_of_an_aismc_design_is_measured():
    twin = ps.digital_twin()
    g = ps.design_aismc(twin, auto=False)
    region = guaranteed_region(g, twin)
    assert any(k.startswith("stiffness deviation survived") for k in region)
    assert any(k.startswith("measured median / worst") for k in region)
    assert guaranteed_region(ps.design_pid(twin), twin) is None  # only the AISMC design measures one
