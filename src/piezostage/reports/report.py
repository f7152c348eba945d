"""The study report: ``report.html`` (self-contained: figures embedded, opens from disk without a
network) and ``report.md`` (the same parts in the same order, figures linked as files beside it).

The shape, top to bottom: the summary (findings in sentences, each computed from ``metrics.json``),
the headline comparison table beside the comparison figure, a table of contents, the registered
sections (:mod:`~piezostage.reports.sections`; one subsection per experiment with its figure beside
its numbers and a one-line reading), an appendix of folded long tables, and the run's provenance.

:func:`write_report` takes the documents the runner writes, so a report can be rebuilt from a
results folder alone (:func:`rebuild_report`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..io import atomic_write_text
from .document import Bullets, Document, Figure, Para, Section, Side, to_html, to_markdown
from .experiment_figures import LABELS
from .provenance import provenance_section
from .sections import PROPOSED, ReportContext, report_sections
from .study_sections import comparison_block, headline

__all__ = ["write_report", "rebuild_report", "build_document", "comparison_table", "headline"]

#: the figure files a results folder may hold
FIGURE_GLOBS = ("*.svg", "*.png")


def _fixed(v) -> str:
    """table number: 2 decimals below 10, 1 below 100, none above (per mille and nm columns)"""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    a = abs(v)
    return f"{v:.2f}" if a < 10 else (f"{v:.1f}" if a < 100 else f"{v:.0f}")


def comparison_table(records, metrics=("e_rms_permille", "e_max_permille"), sep=" / ", *,
                     short: bool = False, ablation=None) -> tuple[list, list]:
    """(header, rows) of the comparison for a terminal: one row per experiment and axis, one column
    per controller (``short``: the controller ids as header), cells 'rms / max'; a failed run
    shows 'failed'. ``ablation``: the records of the extra AISMC column of ``[compare]``
    (metrics.json's compare.aismc_variant.records), a last column"""
    present = {r["controller"] for r in records}
    ctrls = [c for c in LABELS if c in present] + sorted(present - set(LABELS))
    records = list(records) + [r for r in ablation or () if (r["experiment"], r["axis"]) in
                               {(x["experiment"], x["axis"]) for x in records}]
    ctrls += list(dict.fromkeys(r["controller"] for r in ablation or ()))
    idx = {(r["experiment"], r["axis"], r["controller"]): r for r in records}
    header = ["experiment", "axis"] + [c if short else LABELS.get(c, c) for c in ctrls]
    rows = []
    for e, a in dict.fromkeys((r["experiment"], r["axis"]) for r in records):
        row = [e, a]
        for c in ctrls:
            r = idx.get((e, a, c))
            if r is None:
                row.append("")
            elif r.get("status") != "ok" or r.get(metrics[0]) is None:
                row.append("failed")
            else:
                row.append(sep.join(_fixed(r.get(m)) for m in metrics))
        rows.append(row)
    return header, rows


_CSS = """
:root{--fg:#1d1d1f;--muted:#55555c;--line:#d8d8de;--accent:#d62728;--soft:#f6f6f8}
*{box-sizing:border-box}
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;color:var(--fg);max-width:1240px;
margin:0 auto;padding:16px 24px 64px}
header h1{font-size:1.45em;margin:.1em 0 .15em}
.subtitle{color:var(--muted);margin:0 0 .8em;max-width:72em}
h2{font-size:1.2em;margin:1.6em 0 .5em;padding-bottom:.2em;border-bottom:1px solid var(--line)}
h3{font-size:1.05em;margin:1.4em 0 .4em}
#summary{background:#fff8ec;border-left:4px solid var(--accent);padding:.5em 1.1em .6em;margin:0 0 1em}
#summary h2{margin:.2em 0 .3em;border:0;font-size:1.1em}
#summary ul{margin:.2em 0 .1em;padding-left:1.2em}#summary li{margin:.2em 0}
.side{display:grid;grid-template-columns:minmax(0,1.2fr) minmax(0,1fr);gap:20px;align-items:start;margin:.4em 0}
.side.lead{grid-template-columns:minmax(0,1.5fr) minmax(0,1fr)}#comparison th,#comparison td{padding:3px 6px}.side.wide{grid-template-columns:minmax(0,1.9fr) minmax(0,1fr)}
.side.stack{grid-template-columns:minmax(0,1fr)}
@media (max-width:1000px){.side,.side.lead,.side.wide{grid-template-columns:minmax(0,1fr)}}
figure{margin:0}figure img{display:block;width:100%;height:auto;border:1px solid #ececf0;border-radius:3px}
figcaption{color:var(--muted);font-size:.88em;margin:.3em 0 0}
.table-wrap{overflow-x:auto}
table{border-collapse:collapse;margin:.2em 0 .6em;font-size:.86em;font-variant-numeric:tabular-nums}
caption{caption-side:bottom;text-align:left;color:var(--muted);font-size:.92em;padding-top:.3em}
th,td{border:1px solid var(--line);padding:3px 8px}td{white-space:nowrap}th{background:var(--soft);font-weight:600}
.l{text-align:left}.r{text-align:right}td strong{color:#8a1010}
.note{color:var(--muted);font-size:.93em}.reading{font-weight:500;margin:.1em 0 .5em}
nav.toc{background:var(--soft);padding:.3em 1.1em .6em;border-radius:4px}nav.toc h2{border:0;margin:.4em 0 .2em}
nav.toc ul{margin:.2em 0;padding-left:1.1em}nav.toc li{margin:.15em 0}nav.toc .sub{font-size:.93em}
details{margin:.5em 0;border:1px solid var(--line);border-radius:4px;padding:.3em .8em}
details[open]{padding-bottom:.6em}summary{cursor:pointer;font-weight:600}
.provenance{color:var(--muted)}.provenance table{font-size:.82em}.provenance td{white-space:normal;overflow-wrap:anywhere}
a{color:#1f5fa8}
"""


def _context(folder: Path, metrics: dict, run: dict, figures) -> ReportContext:
    designs = {}
    if (folder / "designs.json").is_file():
        try:
            designs = json.loads((folder / "designs.json").read_text(encoding="utf-8"))
        except ValueError:
            designs = {}
    figs = tuple(f for f in dict.fromkeys(figures) if (folder / f).is_file())
    return ReportContext(folder=folder, metrics=metrics, run=run, figures=figs, designs=designs)


def _lead(ctx: ReportContext, sections) -> tuple:
    findings = [s for sec in sections for s in sec.findings(ctx)]
    lead = [Section("summary", "Findings", (Bullets(tuple(findings)),) if findings else
                    (Para("No result to summarise: metrics.json holds no experiment."),), toc=False)]
    table = comparison_block(ctx) if ctx.records else None
    f = ctx.figure("comparison")
    fig = None
    if f is not None:
        n = len({(r["experiment"], r["axis"]) for r in ctx.records})
        wins = sum(1 for e in ctx.experiments for a in ctx.axes(e)
                   if (rs := ctx.ok(e, a)) and min(rs, key=lambda r: r["e_rms_permille"])["controller"] == PROPOSED)
        fig = Figure(f, "Horizontal grouped bar chart on a log scale, one group per row of the table beside it, in "
                        "the same order: the RMS tracking error of every controller in every experiment, with a tick "
                        "at the maximum error; colours as in every figure: "
                        + ", ".join(ctx.label(c) for c in ctx.controllers) + ".",
                     f"Shorter is better. The {ctx.label(PROPOSED)} bar is the shortest in {wins} of {n} runs; the "
                     "ticks show the maximum error over the same window.")
    if table is not None or fig is not None:
        lead.append(Section("comparison", "All experiments at a glance",
                            (Side(tuple(b for b in (table,) if b), tuple(b for b in (fig,) if b), role="lead"),),
                            toc=False))
    return tuple(lead)


def build_document(folder, *, metrics: dict, run: dict, figures) -> Document:
    """the report as a :class:`~piezostage.reports.document.Document` (see the module docstring)"""
    folder = Path(folder)
    ctx = _context(folder, metrics, run, figures)
    sections = report_sections()
    body = []
    for sec in sections:
        blocks = tuple(sec.body(ctx))
        if blocks:
            body.append(Section(sec.id, sec.title, blocks))
    appendix = tuple(b for sec in sections for b in sec.appendix(ctx))
    if appendix:
        body.append(Section("appendix", "Appendix: long tables", appendix))
    body.append(provenance_section(run, metrics))
    suite = metrics.get("suite", "study")
    quick = bool(metrics.get("quick"))
    title = f"{ctx.label(PROPOSED)} and the baselines: study “{suite}”{' (quick run)' if quick else ''}"
    subtitle = ("The study of “An adaptive integral sliding mode control approach for piezoelectric nano-manipulation "
                "with optimal transient performance” on the full-realism digital twin (METHOD §6): identification from "
                "the seed's two excitations, every controller designed from the identified model, tracking "
                "experiments and their metrics."
                + (" Quick run: the suite's [quick] experiments with their shortened durations." if quick else "")
                + " Every number is in metrics.json; the run's provenance is at the bottom.")
    return Document(title=title, subtitle=subtitle, lead=_lead(ctx, sections), sections=tuple(body), css=_CSS)


def write_report(folder, *, metrics: dict, run: dict, figures: list) -> Path:
    """write report.html and report.md into ``folder`` (atomically); ``figures`` are figure file
    names in it. Returns the path of report.html."""
    folder = Path(folder)
    doc = build_document(folder, metrics=metrics, run=run, figures=figures)
    html_path = atomic_write_text(folder / "report.html", to_html(doc, folder))
    atomic_write_text(folder / "report.md", to_markdown(doc))
    return html_path


def rebuild_report(folder) -> Path:
    """rewrite report.html / report.md of a results folder from its metrics.json and run.json"""
    folder = Path(folder)
    metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    run = json.loads((folder / "run.json").read_text(encoding="utf-8"))
    figures = sorted({p.name for g in FIGURE_GLOBS for p in folder.glob(g)})
    return write_report(folder, metrics=metrics, run=run, figures=figures)

