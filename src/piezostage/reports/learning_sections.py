"""The report's "Learning feedforward" section (issue 12): trials of model-inverse ILC on top of
every controller, on the multi-frequency reference and on a raster scan.

Reads ``metrics.json["learning"]`` (written by :mod:`piezostage.experiments.learning_phase`); every
sentence is computed from it.
"""

from __future__ import annotations

from .document import Figure, Para, Section, Side, Table
from .sections import PROPOSED, ReportContext, ReportSection, fmt, register_section

__all__ = ["learning_result"]


def _doc(ctx: ReportContext) -> dict:
    d = ctx.metrics.get("learning") or {}
    return d if d.get("runs") else {}


def _runs(doc: dict, reference: str) -> list:
    return [r for r in doc["runs"] if r["reference"] == reference]


def _ok(runs: list) -> list:
    return [r for r in runs if r.get("after") is not None and r.get("before") is not None]


def learning_result(ctx: ReportContext) -> str | None:
    """the summary's sentence on the learning: the proposed controller before and after on each
    reference, and the best controller with learning"""
    doc = _doc(ctx)
    if not doc:
        return None
    parts = []
    for ref in doc["references"]:
        runs = _ok(_runs(doc, ref["name"]))
        if not runs:
            continue
        where = f"the image region of {ref['name']}" if ref.get("image") else ref["name"]
        ours = next((r for r in runs if r["controller"] == PROPOSED), None)
        best = min(runs, key=lambda r: r["after"])
        txt = ""
        if ours is not None:
            txt = (f"on {where} {ctx.short(PROPOSED)} goes from {fmt(ours['before'])} to {fmt(ours['after'])} ‰ RMS "
                   f"({fmt(ours['before'] / ours['after'])}×)")
        if best is not ours:
            txt += ((", " if txt else f"on {where} ") + f"{ctx.short(best['controller'])} with learning ends lowest at "
                    f"{fmt(best['after'])} ‰ (from {fmt(best['before'])})")
        elif ours is not None and len(runs) > 1:
            txt += ", the lowest of all controllers with learning"
        parts.append(txt)
    if not parts:
        return None
    return (f"**Learning feedforward** ({doc['trials']} trials of model-inverse learning on the reference, "
            "true displacement): " + "; ".join(parts) + ".")


def _findings(ctx: ReportContext) -> list:
    s = learning_result(ctx)
    return [s] if s else []


def _table(ctx: ReportContext, runs: list, image: bool, trials: int) -> Table:
    unit = "Image-region RMS" if image else "RMS"
    header = ("controller", "without [‰]", f"after {trials} trials [‰]", "ratio", "after [nm]") + (
        ("line-to-line [nm]",) if image else ("on y [‰]",))
    rows, bold = [], set()
    ok = _ok(runs)
    best = min(ok, key=lambda r: r["after"]) if ok else None
    for c in ctx.controllers:
        r = next((x for x in runs if x["controller"] == c), None)
        if r is None:
            continue
        if r.get("after") is None:
            rows.append((ctx.label(c), "failed", "", "", "", ""))
            continue
        nm = (r.get("image_e_rms_nm") if image else r.get("e_rms_nm")) or [None]
        extra = (r.get("image_line_dev_rms_nm") if image else r.get("e_measured_rms_permille")) or [None]
        if r is best:
            bold.add((len(rows), 2))
        rows.append((ctx.label(c), fmt(r["before"]), fmt(r["after"]), fmt(r.get("ratio")) + "×", fmt(nm[-1]),
                     fmt(extra[-1])))
    return Table(header, tuple(rows), caption=f"{unit} of the true displacement before and after learning",
                 bold=frozenset(bold))


def _body(ctx: ReportContext) -> list:
    doc = _doc(ctx)
    if not doc:
        return []
    bw = doc.get("sensor_bandwidth_hz") or 0.0
    out = [Para(f"A learned feedforward on top of each controller: {doc['trials']} trials of reference-modification "
                f"iterative learning (ps.learning; the regularised inverse of the loop linearised on the identified "
                f"design model, a zero-phase Q-filter, gain 1); each trial starts from rest, lets the loop settle for whole periods "
                f"covering at least {fmt(doc['settle_s'] * 1e3)} ms and learns from the next {doc['learned_from_periods']}"
                + (f", the sensor's datasheet bandwidth ({fmt(bw / 1e3)} kHz) shaping the reading's target" if bw else "")
                + ". Trial 0 is the controller alone; errors on the true displacement over the learned periods "
                "(the reading, which the learning makes follow the reference through the sensor's lag, is shown "
                "against the reference itself).",
                role="note")]
    for ref in doc["references"]:
        runs = _runs(doc, ref["name"])
        if not runs:
            continue
        ok = _ok(runs)
        failed = [r for r in runs if r.get("error")]
        if ok:
            best = min(ok, key=lambda r: r["after"])
            worst = min(ok, key=lambda r: r["ratio"] or 0.0)
            lo, hi = min(r["ratio"] for r in ok), max(r["ratio"] for r in ok)
            if lo >= 1:
                cut = f"learning cuts the error by {fmt(lo)}–{fmt(hi)}× (least for {ctx.short(worst['controller'])})"
            else:
                raised = [r for r in ok if r["ratio"] < 1]
                cut = (f"learning cuts the error by up to {fmt(hi)}×, but raises it for "
                       + ", ".join(f"{ctx.short(r['controller'])} ({fmt(r['before'])} → {fmt(r['after'])} ‰)"
                                   for r in raised))
            reading = f"With learning {ctx.label(best['controller'])} tracks best ({fmt(best['after'])} ‰ RMS); {cut}."
        else:
            reading = "No controller completed its learning trials."
        if failed:
            reading += " Failed: " + "; ".join(f"{ctx.short(r['controller'])} ({r['error']})" for r in failed) + "."
        blocks = [Para(f"Reference: {ref['description']}; period {fmt(ref['period_s'] * 1e3)} ms, range "
                       f"{fmt(ref['range_um'])} µm; {ref['periods']} periods per trial, the first "
                       f"{ref['settle_periods']} to settle.", role="note")]
        side = (Para(reading, role="reading"), _table(ctx, runs, bool(ref.get("image")), doc["trials"]))
        fig = ref.get("figure")
        if fig and ctx.figure(fig.rsplit(".", 1)[0]):
            blocks.append(Side((Figure(fig, f"RMS tracking error per learning trial on {ref['name']} for each controller, "
                                            "log scale, trial 0 without learning.",
                                       "Each line should fall over the first trials and then stay flat: the floor is "
                                       "the sensor noise the loop puts on the displacement."),), side, role="wide"))
        else:
            blocks.extend(side)
        out.append(Section(f"learning-{ref['name']}", ref["name"], tuple(blocks), level=3))
    return out


register_section(ReportSection("learning", "Learning feedforward", 60, body=_body, findings=_findings))
