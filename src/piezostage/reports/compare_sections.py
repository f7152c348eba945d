"""The report's "METHOD as written, side by side" section (issue 11 item 8): the AISMC of the other
design variant (METHOD §3.8 as written beside the study's robust AISMC) through the same
experiments, and the study's headline experiments with every controller designed from the other
design model (nominal vs identified).

Reads ``metrics.json["compare"]`` (written by :func:`piezostage.experiments.runner.compare_phase`);
every sentence is computed from it. The extra AISMC column also appears in the headline comparison
table (:func:`ablation_column`).
"""

from __future__ import annotations

from .document import Para, Table
from .sections import PROPOSED, ReportContext, ReportSection, fmt, register_section

__all__ = ["ablation_column", "run_cell"]


def _compare(ctx: ReportContext) -> dict:
    return ctx.metrics.get("compare") or {}


def ablation_column(metrics: dict) -> tuple[str, str, dict] | None:
    """(column id, label, {(experiment, axis): record}) of the extra AISMC column, or None"""
    av = (metrics.get("compare") or {}).get("aismc_variant")
    if not av:
        return None
    return av["column"], av["label"], {(r["experiment"], r["axis"]): r for r in av.get("records") or []}


def _ok(r) -> bool:
    return r is not None and r.get("status") == "ok" and r.get("e_rms_permille") is not None


def run_cell(r, metrics=("e_rms_permille", "e_max_permille")) -> str:
    """a table cell 'rms / max' of a record ('' when absent, 'failed' when the run failed)"""
    if r is None:
        return ""
    if not _ok(r):
        return "failed"
    return " / ".join(fmt(r.get(m)) for m in metrics)


def _settle(r) -> str:
    if not _ok(r) or "settling_ms" not in r:
        return ""
    return "not settled" if r.get("settling_ms") is None else fmt(r["settling_ms"])


def _variant_rows(ctx: ReportContext) -> tuple[list, list]:
    col = ablation_column(ctx.metrics)
    if col is None:
        return [], []
    _, _, idx = col
    rows, pairs = [], []
    for e in ctx.experiments:
        for a in ctx.axes(e):
            ours = next((r for r in ctx.records if (r["experiment"], r["axis"], r["controller"]) == (e, a, PROPOSED)), None)
            other = idx.get((e, a))
            if other is None:
                continue
            ratio = (fmt(other["e_rms_permille"] / ours["e_rms_permille"]) + "×"
                     if _ok(ours) and _ok(other) and ours["e_rms_permille"] > 0 else "–")
            rows.append((e, a, run_cell(ours), run_cell(other), ratio, _settle(ours), _settle(other)))
            if _ok(ours) and _ok(other):
                pairs.append((e, a, ours, other))
    return rows, pairs


def _design_rows(ctx: ReportContext) -> tuple[list, dict]:
    dm = _compare(ctx).get("design_model") or {}
    recs = {(r["experiment"], r["axis"], r["controller"]): r for r in dm.get("records") or []}
    rows = []
    for e in dm.get("experiments") or []:
        for a in ctx.axes(e):
            for c in ctx.controllers:
                first = next((r for r in ctx.records if (r["experiment"], r["axis"], r["controller"]) == (e, a, c)), None)
                second = recs.get((e, a, c))
                if first is None and second is None:
                    continue
                rows.append((e, a, ctx.label(c), run_cell(first), run_cell(second)))
    return rows, dm


def _variant_sentence(ctx: ReportContext) -> str | None:
    col = ablation_column(ctx.metrics)
    _, pairs = _variant_rows(ctx)
    if col is not None and pairs:
        label = col[1]
        head = next((p for p in pairs if p[0] == "multi"), pairs[0])
        e, a, ours, other = head
        worse = sum(1 for p in pairs if p[3]["e_rms_permille"] > p[2]["e_rms_permille"])
        tr = next((p for p in pairs if "settling_ms" in p[2]), None)
        tail = ""
        if tr is not None:
            tail = (f"; in {tr[0]} it settles to 100 nm in {_settle(tr[3])} ms against {_settle(tr[2])} ms")
        return (f"**{label}** (rule bandwidth, no lag terms, no stiffness estimate), run beside "
                f"{ctx.short(PROPOSED)} through the same experiments: {fmt(other['e_rms_permille'])} ‰ RMS against "
                f"{fmt(ours['e_rms_permille'])} ‰ in {e}; larger error in {worse} of {len(pairs)} runs{tail}.")
    return None


def _design_sentence(ctx: ReportContext) -> str | None:
    rows, dm = _design_rows(ctx)
    if dm and dm.get("records"):
        recs = {(r["experiment"], r["axis"], r["controller"]): r for r in dm["records"]}
        e = "multi" if "multi" in dm.get("experiments", []) else dm["experiments"][0]
        first = next((r for r in ctx.ok(e, "x", PROPOSED)), None)
        second = recs.get((e, "x", PROPOSED))
        if _ok(first) and _ok(second):
            return (f"**Designed from the {dm['design_model']} model** instead of the {dm.get('of')} one "
                    f"({', '.join(dm['experiments'])}): {ctx.short(PROPOSED)} {fmt(second['e_rms_permille'])} ‰ RMS "
                    f"in {e} against {fmt(first['e_rms_permille'])} ‰.")
    return None


def _findings(ctx: ReportContext) -> list:
    return [s for s in (_variant_sentence(ctx), _design_sentence(ctx)) if s]


def _reading(sentence: str | None) -> list:
    """the summary's sentence as the one-line reading above its table"""
    return [Para(sentence.replace("**", ""), role="reading")] if sentence else []


def _body(ctx: ReportContext) -> list:
    out = []
    col = ablation_column(ctx.metrics)
    rows, _ = _variant_rows(ctx)
    if col is not None and rows:
        out.append(Para(f"{col[1]}: the AISMC of METHOD §3.8 with its own rules (bandwidth ω_n τ_loop = 0.35, "
                        "a T_s = 0.25, ρ_l = 0.5, …), Eq. (7) and §3.5 literally (τ_p = τ_v = 0) and no online "
                        "stiffness estimate, designed from the same design model and run through every experiment "
                        f"of {ctx.short(PROPOSED)} on the same plant and noise draw. The numbers are computed by "
                        "this run, not copied.", role="note"))
        out += _reading(_variant_sentence(ctx))
        out.append(Table(("experiment", "axis", f"{ctx.label(PROPOSED)} RMS / max [‰]", f"{col[1]} RMS / max [‰]",
                          "ratio of RMS", "settling [ms]", "settling, as written [ms]"), tuple(rows), left=2,
                         caption="RMS / max tracking error [‰ of the range] on the true displacement over each "
                                 "window; settling to 100 nm in the transient tests. benchmarks/RESULTS.md explains "
                                 "the as-written settling time against METHOD §6.6's 4.6 ms."))
    drows, dm = _design_rows(ctx)
    if drows:
        out.append(Para(f"A second study variant: every controller designed from the {dm['design_model']} model "
                        f"instead of the {dm.get('of')} one, on the headline experiments only "
                        f"({', '.join(dm['experiments'])}; a full second study would double the run time).",
                        role="note"))
        out += _reading(_design_sentence(ctx))
        out.append(Table(("experiment", "axis", "controller", f"designed from {dm.get('of')} RMS / max [‰]",
                          f"designed from {dm['design_model']} RMS / max [‰]"), tuple(drows), left=3,
                         caption="Same plant, same noise draw; only the design model differs."))
    return out


register_section(ReportSection("compare", "METHOD as written, side by side", 35, body=_body, findings=_findings))
