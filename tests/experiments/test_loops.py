"""The study's loop phase and the report's "Loop margins" section."""

import piezostage as ps
from piezostage.experiments.loops import loop_phase
from piezostage.reports.loop_sections import _body, _findings
from piezostage.reports.sections import ReportContext, report_sections


def test_quick_study_has_one_loop_per_controller_with_figures(quick_study):
    loops = quick_study["metrics"]["loops"]
    assert [e["controller"] for e in loops] == ["aismc", "pid", "smc", "smc-pi"]
    for e in loops:
        lin = e["linearised"]
        assert e["stable"] and lin["gain_margin_db"] > 0 and 0 < lin["phase_margin_deg"] < 180
        assert "measured" not in e                     # --quick: linearised only
        for name in e["figures"].values():
            assert (quick_study["out"] / name).is_file()
    md = (quick_study["out"] / "report.md").read_text()
    assert "## Loop margins" in md and "**Loop margins**" in md
    assert "loops" in [s.id for s in report_sections()]


def test_measured_loops_and_the_section(tmp_path, twin):
    designs = {"pid": ("pid", ps.design_pid(twin)), "smc": ("smc", ps.design_smc(twin)),
               "smc again": ("smc", ps.design_smc(twin))}
    loops, files = loop_phase(designs, twin, tmp_path, measure=True, figures=True, seed=3)
    assert [e["design"] for e in loops] == ["pid", "smc"]          # one loop per controller kind
    for e in loops:
        assert abs(e["measured"]["gain_margin_db"] - e["linearised"]["gain_margin_db"]) < 1.0
        assert abs(e["measured"]["phase_margin_deg"] - e["linearised"]["phase_margin_deg"]) < 5.0
    assert len(files) == 4 and all(p.suffix == ".png" or p.suffix == ".svg" for p in files)
    ctx = ReportContext(folder=tmp_path, metrics={"loops": loops}, run={}, figures=tuple(p.name for p in files))
    (finding,) = _findings(ctx)
    assert "PID" in finding and "agree within" in finding
    blocks = _body(ctx)
    assert len(blocks) == 3 and blocks[1].id == "loop-pid"
    assert _body(ReportContext(folder=tmp_path, metrics={}, run={})) == []
