"""The report's shape: findings computed from metrics.json, the first screen, one section per
experiment, folded appendix, provenance apart from the results, pluggable sections."""

import copy
import json
import re

import numpy as np
import pytest

from piezostage.reports import document as doc
from piezostage.reports.figures import envelope, thin
from piezostage.reports.provenance import study_fingerprint
from piezostage.reports.report import build_document, write_report
from piezostage.reports.sections import ReportSection, register_section, report_sections, unregister_section


def _rec(experiment, controller, rms, axis="x", **extra):
    r = {"experiment": experiment, "axis": axis, "controller": controller, "status": "ok", "e_rms_permille": rms,
         "e_max_permille": 2.5 * rms, "e_rms_nm": 20 * rms, "e_max_nm": 50 * rms, "e_rms_permille_measured": rms,
         "e_max_permille_measured": 2 * rms, "du_std_mV": 2.0, "u_tv_V": 4.0, "k_hat_mean": None, "k_hat_final": None,
         "saturation_s": 0.0}
    r.update(extra)
    return r


@pytest.fixture
def docs():
    recs = [_rec("multi", "aismc", 0.5, k_hat_mean=50.0, k_hat_final=51.0), _rec("multi", "pid", 20.0),
            _rec("multi", "smc-pi", 4.0),
            _rec("sine-50hz", "aismc", 3.0), _rec("sine-50hz", "pid", 60.0), _rec("sine-50hz", "smc-pi", 2.0),
            _rec("xy", "aismc", 0.4), _rec("xy", "pid", 15.0), _rec("xy", "aismc", 0.45, axis="y"),
            _rec("xy", "pid", 16.0, axis="y"),
            _rec("step", "aismc", 1.0, settling_ms=4.2, e_1ms_nm=800.0, e_2ms_nm=300.0),
            _rec("step", "pid", 30.0, settling_ms=None, e_1ms_nm=8000.0, e_2ms_nm=7000.0)]
    metrics = {"version": "0", "suite": "t", "quick": False, "status": "complete", "experiments": recs,
               "identification": {"design_model": "identified", "family": "hfm", "dynamics": "full",
                                  "design_record": "paper-multi",
                                  "records": {"paper-multi": {"role": "fit", "u_range_V": [0, 5], "y_range_um": [0, 60],
                                                             "model_rms_nm": 2.0, "model_rms_permille": 0.03,
                                                             "model_max_nm": 8.0},
                                              "paper-sine": {"role": "validation", "u_range_V": [0, 2],
                                                            "y_range_um": [0, 22], "model_rms_nm": 2.5,
                                                            "model_rms_permille": 0.11, "model_max_nm": 9.0}}}}
    run = {"version": "0", "started": "2026-01-01T00:00:00+0000", "timings": {"total_s": 12.5, "experiment_s": {"multi": 3.0}},
           "seeds": {"study": 0, "identification": 1, "experiments": {"multi": 2}}, "jobs": 1, "command_line": "x",
           "config": {"experiments": [{"name": "step", "reference": {"kind": "transient", "mean_um": 20.0}}]}}
    return metrics, run


def _findings(d) -> list:
    summary = d.lead[0]
    assert summary.id == "summary"
    return list(summary.blocks[0].items)


def test_findings_are_computed_from_the_metrics(docs, tmp_path):
    metrics, run = docs
    f = _findings(build_document(tmp_path, metrics=metrics, run=run, figures=[]))
    assert "multi (axis x)" in f[0] and "0.5 ‰ RMS" in f[0] and "SMC + inv. PI (B3)" in f[0] and "**8× smaller**" in f[0]
    # 4 of 5 runs: beaten in sine-50hz by B3, largest error there
    assert "**4 of 5**" in f[1] and "beaten in sine-50hz by SMC + inv. PI (B3) (2 vs 3 ‰)" in f[1]
    assert "Its largest error is in sine-50hz: 3 ‰ RMS" in f[1]
    assert "x_d(0) = 20 µm" in f[2] and "4.2 ms (step)" in f[2] and "no baseline settles" in f[2]
    assert "paper-sine with 2.5 nm RMS error" in f[3]
    # change the numbers: the sentences follow (nothing is written by hand)
    worse = copy.deepcopy(metrics)
    for r in worse["experiments"]:
        if r["experiment"] == "multi" and r["controller"] == "aismc":
            r["e_rms_permille"] = 8.0
        if r["experiment"] == "xy" and r["controller"] == "pid" and r["axis"] == "y":
            r["status"], r["error"] = "failed", "simulation failed: diverged"
    f = _findings(build_document(tmp_path, metrics=worse, run=run, figures=[]))
    assert "8 ‰ RMS" in f[0] and "**2× larger**" in f[0]
    assert "**2 of 4**" in f[1] and "beaten in multi by SMC + inv. PI (B3) (4 vs 8 ‰)" in f[1]
    assert "**1 run failed:** PID + FF (B1) in xy (y): simulation failed: diverged" in f[2]


def test_one_section_per_experiment_with_its_reading(docs, tmp_path):
    metrics, run = docs
    d = build_document(tmp_path, metrics=metrics, run=run, figures=[])
    ids = [s.id for s in d.sections]
    assert ids[:3] == ["experiments", "transient", "identification"] and ids[-2:] == ["appendix", "provenance"]
    exp = next(s for s in d.sections if s.id == "experiments")
    subs = [b for b in exp.blocks if isinstance(b, doc.Section)]
    assert [s.id for s in subs] == ["exp-multi", "exp-sine-50hz", "exp-xy", "exp-step"]
    side = next(b for b in subs[1].blocks if isinstance(b, doc.Side))
    reading = side.side[0]
    assert reading.role == "reading" and reading.text.startswith("SMC + inv. PI (B3) has the lowest error here: 2 ‰")
    xy = next(b for b in subs[2].blocks if isinstance(b, doc.Side))
    assert xy.side[0].text.startswith("On every axis (x, y) AISMC has the lowest error: 0.4–0.45 ‰ RMS")
    table = xy.side[1]
    assert table.header[:2] == ("controller", "axis") and len(table.rows) == 4
    assert {table.rows[i][0] for i, _ in table.bold} == {"AISMC (proposed)"}
    # the appendix folds the long tables
    appendix = next(s for s in d.sections if s.id == "appendix")
    assert appendix.blocks and all(isinstance(b, doc.Fold) for b in appendix.blocks)


def test_html_and_markdown_have_the_same_shape(docs, tmp_path):
    metrics, run = docs
    write_report(tmp_path, metrics=metrics, run=run, figures=[])
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    order = ["summary", "comparison", "contents", "experiments", "exp-multi", "transient", "identification", "appendix",
             "provenance"]
    pos = [html.index(f"id='{i}'") for i in order]
    assert pos == sorted(pos)
    heads = re.findall(r"<h([23])>(.*?)</h\1>", html)
    md_heads = re.findall(r"^(##+) (.*)$", md, flags=re.M)
    assert [t for _, t in heads] == [t for _, t in md_heads]
    assert html.count("<details>") == md.count("<details>") > 0
    # every TOC link has its anchor in both
    for target in re.findall(r"href='#([^']+)'", html):
        assert f"id='{target}'" in html and f'<a id="{target}"></a>' in md


def test_provenance_is_apart_from_the_results(docs, tmp_path):
    metrics, run = docs
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for folder in (a, b, c):
        folder.mkdir()
        (folder / "metrics.json").write_text(json.dumps(metrics))
    other = dict(run, started="2027-05-05T10:00:00+0000", timings={"total_s": 99.0}, command_line="y")
    write_report(a, metrics=metrics, run=run, figures=[])
    write_report(b, metrics=metrics, run=other, figures=[])
    assert (a / "report.html").read_bytes() != (b / "report.html").read_bytes()  # the provenance differs
    assert study_fingerprint(a) == study_fingerprint(b)
    assert set(study_fingerprint(a)) == {"metrics.json", "report.html", "report.md"}
    changed = copy.deepcopy(metrics)
    changed["experiments"][0]["e_rms_permille"] = 0.51
    write_report(c, metrics=changed, run=run, figures=[])
    assert study_fingerprint(c)["report.html"] != study_fingerprint(a)["report.html"]
    html = (a / "report.html").read_text(encoding="utf-8")
    assert html.count(doc.PROVENANCE_BEGIN) == 1 and html.index(doc.PROVENANCE_BEGIN) > html.index("id='appendix'")
    assert "2026-01-01" in html and "2026-01-01" not in doc.strip_provenance(html)
    assert "2026-01-01" not in doc.strip_provenance((a / "report.md").read_text(encoding="utf-8"))


def test_a_registered_section_joins_toc_summary_appendix_and_markdown(docs, tmp_path):
    metrics, run = docs
    seen = []

    def body(ctx):
        seen.append(len(ctx.records))
        return [doc.Para(f"worst draw of {len(ctx.records)} records", role="reading")]

    sec = ReportSection("plugin", "Plug-in", 55, body=body,
                        findings=lambda ctx: ["**Plug-in:** the worst draw doubles the error."],
                        appendix=lambda ctx: [doc.Fold("Every draw", (doc.Table(("draw",), (("1",),)),))])
    register_section(sec)
    try:
        with pytest.raises(ValueError, match="already registered"):
            register_section(sec)
        secs = report_sections()
        assert [s.id for s in secs].index("plugin") == sum(s.order < 55 for s in secs)
        write_report(tmp_path, metrics=metrics, run=run, figures=[])
    finally:
        unregister_section("plugin")
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert seen == [len(metrics["experiments"])]
    assert "href='#plugin'" in html and "worst draw of 12 records" in html
    assert html.index("the worst draw doubles") < html.index("id='contents'")
    assert html.index("id='identification'") < html.index("id='plugin'") < html.index("id='appendix'")
    assert "<summary>Every draw</summary>" in md and "## Plug-in" in md
    assert "plugin" not in [s.id for s in report_sections()]


def test_quick_report_first_screen_figures_and_size(quick_study):
    out = quick_study["out"]
    html = (out / "report.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    assert (out / "report.html").stat().st_size < 5e6  # self-contained and light
    imgs = re.findall(r"<figure id='fig-([^']+)'><img src='data:image/svg\+xml;base64,[^']+' alt='([^']+)'>"
                      r"<figcaption>([^<]+)", html)
    assert len(imgs) == html.count("<img ") == len(list(out.glob("*.svg")))
    for stem, alt, caption in imgs:
        assert len(alt) > 40 and len(caption) > 30, stem
    assert html.index("id='summary'") < html.index("id='fig-comparison'") < html.index("id='contents'")
    metrics = quick_study["metrics"]
    ai = next(r for r in metrics["experiments"] if (r["experiment"], r["controller"]) == ("multi", "aismc"))
    summary = html[html.index("id='summary'"):html.index("id='comparison'")]
    from piezostage.reports.sections import fmt

    assert f"{fmt(ai['e_rms_permille'])} ‰ RMS" in summary
    # nothing to fetch: every src is a data URI, every link an anchor in the page, no stylesheet or script files
    assert all(v.startswith("data:") for v in re.findall(r"src='([^']*)'", html))
    assert all(v.startswith("#") for v in re.findall(r"href='([^']*)'", html))
    assert "<link" not in html and "<script" not in html and "url(" not in html
    for stem, _, _ in imgs:
        assert f"]({stem}.svg)" in md


def test_envelope_keeps_the_first_extreme_of_every_bin():
    """the vectorised envelope equals np.argmin / np.argmax bin by bin (first of tied extremes; NaN and
    inf count as 0 for the choice and are kept as they are)"""
    rng = np.random.default_rng(4)
    for n in (4001, 10_007, 50_000):
        t = np.arange(n) * 1e-4
        for y in (rng.standard_normal(n), np.round(rng.standard_normal(n)),
                  np.where(rng.random(n) < 0.1, np.nan, rng.standard_normal(n)),
                  np.where(rng.random(n) < 0.05, np.inf, 1.0)):
            edges = np.linspace(0, n, 2001).astype(np.int64)
            f = np.where(np.isfinite(y), y, 0.0)
            want = {0, n - 1}
            for a, b in zip(edges[:-1], edges[1:]):
                want |= {a + int(np.argmin(f[a:b])), a + int(np.argmax(f[a:b]))}
            want = np.array(sorted(want))
            ((tt, yy),) = envelope(t, y)
            assert np.array_equal(tt, t[want]) and np.array_equal(yy, y[want], equal_nan=True)


def test_figures_are_reproducible_and_lines_keep_their_extremes(tmp_path):
    from piezostage.reports.experiment_figures import comparison_figure

    recs = [_rec("multi", "aismc", 0.5), _rec("multi", "pid", 20.0), _rec("sine", "aismc", 1.0),
            dict(_rec("sine", "pid", 2.0), status="failed", e_rms_permille=None)]
    a = comparison_figure(recs, tmp_path / "a.svg").read_bytes()
    b = comparison_figure(recs, tmp_path / "b.svg").read_bytes()
    assert a == b and b"<dc:date>" not in a and b"<text" in a  # text stays text
    t = np.linspace(0.0, 1.0, 200_001)
    y = np.sin(2 * np.pi * 7 * t) + 1e-3 * np.cos(2 * np.pi * 4000 * t)
    y[123_456] = 5.0  # one spike
    ((tt, yy),) = envelope(t, y)
    assert len(yy) <= 4002 and yy.max() == 5.0 and yy.min() == y.min() and np.all(np.diff(tt) > 0)
    assert envelope(t[:100], y[:100])[0][1] is not None and len(envelope(t[:100], y[:100])[0][1]) == 100
    u, v = thin(t, y, max_points=1000)
    assert len(u) <= 1001 and u[-1] == t[-1]


@pytest.mark.parametrize("tight", [True, (0.0, 0.0, 1.0, 0.9)])
def test_a_laid_out_figure_is_saved_as_matplotlib_lays_it_out(tmp_path, tight):
    """save_figure's tight layout (each axes' box computed once, each axis's ticks placed once per state, no
    layout engine left for savefig) gives the bytes of matplotlib's own tight_layout + savefig, and leaves
    the axes as they were"""
    import io

    import matplotlib

    from piezostage.reports.figures import _SAVE_RC, _plt, save_figure

    def figure():
        plt = _plt()
        fig, axs = plt.subplots(2, 2, figsize=(6.0, 4.0))
        for i, ax in enumerate(axs.flat):
            ax.plot(np.arange(10.0), np.arange(10.0) ** (i + 1), label=f"line {i}")
            ax.set_ylabel(f"quantity {i} [unit]")
            ax.set_title(f"panel {i}")
        fig.suptitle("four panels")
        return fig

    fig = figure()
    fig.tight_layout(**({} if tight is True else {"rect": tight}))
    want = io.BytesIO()
    with matplotlib.rc_context(_SAVE_RC):
        fig.savefig(want, format="svg", dpi=100, metadata={"Date": None})
    _plt().close(fig)
    fig = figure()
    axes = list(fig.axes)
    got = save_figure(fig, tmp_path / "f.svg", tight=tight).read_bytes()
    assert got == want.getvalue()
    assert all("get_tightbbox" not in vars(ax) for ax in axes)
    assert all("_update_ticks" not in vars(a) for ax in axes for a in (ax.xaxis, ax.yaxis))  # its own again


@pytest.mark.parametrize("fmt", [".svg", ".png"])
def test_a_cropped_figure_is_saved_as_matplotlibs_crop_with_one_draw(tmp_path, fmt):
    """save_figure's crop (``tight=None``) leaves out matplotlib's layout-only draw before the tight box, and
    places the ticks of the two panels' shared axis once per state:
    the bytes of matplotlib's own ``bbox_inches="tight"``, one draw instead of two, and the figure's draw
    is the class's again afterwards (log axes, a legend at "best", a title and a text box: what the
    layout-only draw could have placed)"""
    import io

    import matplotlib
    import matplotlib.figure as mfigure

    from piezostage.reports.figures import _METADATA, _SAVE_RC, _plt, save_figure

    def figure():
        plt = _plt()
        fig, (a, b) = plt.subplots(2, 1, figsize=(5.0, 5.0), sharex=True)
        f = np.geomspace(1.0, 1e4, 300)
        a.semilogx(f, 20 * np.log10(1.0 / f), label="|L|")
        b.semilogx(f, -90.0 - f / 100.0, label="arg L")
        a.legend(loc="best", frameon=False)
        b.text(0.99, 0.95, "a note", transform=b.transAxes, ha="right", va="top")
        a.set_title("a loop")
        return fig

    fig = figure()
    want = io.BytesIO()
    with matplotlib.rc_context(_SAVE_RC):
        fig.savefig(want, format=fmt[1:], dpi=200 if fmt == ".png" else 100, bbox_inches="tight",
                    metadata=_METADATA[fmt])
    _plt().close(fig)
    fig = figure()
    draws = []
    real = mfigure.Figure.draw
    try:
        mfigure.Figure.draw = lambda self, renderer: draws.append(1) or real(self, renderer)
        got = save_figure(fig, tmp_path / f"f{fmt}").read_bytes()
    finally:
        mfigure.Figure.draw = real
    assert got == want.getvalue()
    assert len(draws) == 1 and "draw" not in vars(fig)
    assert all("_update_ticks" not in vars(a) for ax in fig.axes for a in (ax.xaxis, ax.yaxis))


def test_text_extents_shared_across_figures_give_matplotlibs_bytes(tmp_path):
    """the figures of a process share their text measurements (keyed by renderer, font rc, text, font and dpi):
    a figure saved after others that measured the same labels (at another font size, as PNG and as SVG) has
    the bytes of matplotlib's own measurement, and matplotlib's function is its own again afterwards"""
    import io

    import matplotlib
    import matplotlib.text as mtext

    from piezostage.reports import figures
    from piezostage.reports.figures import _METADATA, _SAVE_RC, _plt, save_figure

    def figure(size=9.0):
        plt = _plt()
        with matplotlib.rc_context({"font.size": size, "xtick.labelsize": size, "ytick.labelsize": size}):
            fig, ax = plt.subplots(figsize=(4.0, 3.0))
            ax.loglog(np.geomspace(1.0, 1e4, 50), np.geomspace(1.0, 1e-3, 50), label="a line")
            ax.set_xlabel("frequency [Hz]")
            ax.set_title("µm and ‰")
            ax.legend()
        return fig

    own = mtext._get_text_metrics_with_cache
    figures._TEXT_METRICS.clear()
    fig = figure()
    want = io.BytesIO()
    with matplotlib.rc_context(_SAVE_RC):
        fig.savefig(want, format="svg", dpi=100, bbox_inches="tight", metadata=_METADATA[".svg"])
    _plt().close(fig)
    save_figure(figure(14.0), tmp_path / "big.svg")
    save_figure(figure(), tmp_path / "same.png")
    n = len(figures._TEXT_METRICS)
    assert n > 0
    assert save_figure(figure(), tmp_path / "f.svg").read_bytes() == want.getvalue()
    assert save_figure(figure(), tmp_path / "g.svg").read_bytes() == want.getvalue()
    assert len(figures._TEXT_METRICS) > n  # the SVG renderer's extents are its own, not the PNG's
    assert mtext._get_text_metrics_with_cache is own
