"""The study's learning phase and the report's "Learning feedforward" section (issue 12)."""

import piezostage as ps
from piezostage.experiments.learning_phase import QUICK_TRIALS, learning_phase
from piezostage.reports.learning_sections import _body, _findings, learning_result
from piezostage.reports.sections import ReportContext, report_sections


def test_quick_study_learns_on_multi_and_the_raster(quick_study):
    doc = quick_study["metrics"]["learning"]
    assert doc["trials"] == QUICK_TRIALS and [r["name"] for r in doc["references"]] == ["multi", "raster-50hz"]
    runs = {(r["reference"], r["controller"]): r for r in doc["runs"]}
    for ref in ("multi", "raster-50hz"):
        aismc = runs[(ref, "aismc")]
        assert len(aismc["e_rms_permille"]) == QUICK_TRIALS + 1
        assert aismc["after"] < aismc["before"] / 5             # a few trials already cut the error
        for c in ("pid", "smc"):
            assert runs[(ref, c)]["after"] < runs[(ref, c)]["before"] / 5
    assert "image_line_dev_rms_nm" in runs[("raster-50hz", "aismc")]
    for ref in doc["references"]:
        assert (quick_study["out"] / ref["figure"]).is_file()
    md = (quick_study["out"] / "report.md").read_text()
    assert "## Learning feedforward" in md and "**Learning feedforward**" in md
    head = md[: md.index("## Learning feedforward")]
    assert "**Learning feedforward**" in head                    # the summary at the top has the learning result
    assert "learning" in [s.id for s in report_sections()]


def test_phase_and_section_from_a_small_run(tmp_path, twin):
    """two controllers on the nominal twin: the phase's document, its figure, the section's sentences"""
    fs = 20e3
    designs = {"aismc": ("aismc", ps.design_aismc(twin, fs=fs, auto=False)),
               "pid": ("pid", ps.design_pid(twin, fs=fs, kd=0.0, notch=False)), "smc": ("smc", None)}
    doc, files = learning_phase(designs, twin, twin, tmp_path, multi=ps.multi_reference(), fs=fs, quick=True,
                                figures=True, seed=1)
    assert [f.name for f in files] == ["learning-multi.svg", "learning-raster-50hz.svg"]
    runs = {(r["reference"], r["controller"]): r for r in doc["runs"]}
    assert runs[("multi", "smc")]["error"] == "design failed"
    pid = runs[("multi", "pid")]
    assert pid["method"] == "inverse" and pid["rho"] < 1 and pid["ratio"] > 30   # the plain PID has much to learn
    ctx = ReportContext(folder=tmp_path, metrics={"learning": doc}, run={}, figures=tuple(p.name for p in files))
    sentence = learning_result(ctx)
    a = runs[("multi", "aismc")]
    assert sentence.startswith("**Learning feedforward** (3 trials")
    assert f"AISMC goes from {a['before']:.3g} to {a['after']:.3g}" in sentence
    assert _findings(ctx) == [sentence]
    blocks = _body(ctx)
    assert [b.id for b in blocks[1:]] == ["learning-multi", "learning-raster-50hz"]
    assert _body(ReportContext(folder=tmp_path, metrics={}, run={})) == [] and learning_result(
        ReportContext(folder=tmp_path, metrics={}, run={})) is None
