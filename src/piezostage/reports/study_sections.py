"""The built-in sections of the study report: the experiments (one subsection each), the
finite-time transient test and the identification. Every sentence is computed from metrics.json;
nothing here states a result by hand.
"""

from __future__ import annotations

import re

from .compare_sections import ablation_column, run_cell
from .document import Figure, Fold, Para, Section, Side, Table
from .sections import PROPOSED, ReportContext, ReportSection, fmt, ratio_phrase, register_section

__all__ = ["headline", "tracking_reading", "experiment_sections"]


# ------------------------------------------------------------------------------------------------
# comparisons
# ------------------------------------------------------------------------------------------------
def _best(recs: list, metric: str = "e_rms_permille"):
    return min(recs, key=lambda r: r[metric]) if recs else None


def headline(records: list, experiment: str = "multi") -> dict | None:
    """the proposed controller against the best baseline on ``experiment`` (axis x): RMS/max
    [per mille, nm] and the ratio of RMS errors (baseline / proposed)"""
    rs = [r for r in records if r["experiment"] == experiment and r["axis"] == "x" and r.get("status") == "ok"
          and r.get("e_rms_permille") is not None]
    ai = next((r for r in rs if r["controller"] == PROPOSED), None)
    b = _best([r for r in rs if r["controller"] != PROPOSED])
    if ai is None or b is None:
        return None
    return {"experiment": experiment, "aismc_rms": ai["e_rms_permille"], "aismc_max": ai["e_max_permille"],
            "aismc_rms_nm": ai["e_rms_nm"], "aismc_max_nm": ai["e_max_nm"], "best_baseline": b["controller"],
            "baseline_rms": b["e_rms_permille"], "baseline_max": b["e_max_permille"],
            "ratio": b["e_rms_permille"] / ai["e_rms_permille"] if ai["e_rms_permille"] > 0 else float("inf")}


def _headline_experiment(ctx: ReportContext) -> str | None:
    """the multi-frequency experiment (the paper's headline), else the first one with a comparison"""
    names = ctx.experiments
    kinds = {n: (ctx.experiment_config(n).get("reference") or {}).get("kind") for n in names}
    for n in ["multi"] + [n for n in names if kinds[n] == "multi"] + names:
        if n in names and headline(ctx.records, n) is not None:
            return n
    return None


def tracking_reading(ctx: ReportContext, experiment: str) -> str:
    """one line: who tracks best in ``experiment`` and by how much"""
    axes = ctx.axes(experiment)
    parts = []
    wins, lines = [], []
    for a in axes:
        rs = ctx.ok(experiment, a)
        ours = next((r for r in rs if r["controller"] == PROPOSED), None)
        base = _best([r for r in rs if r["controller"] != PROPOSED])
        best = _best(rs)
        if ours is None:
            failed = next((r for r in ctx.records if r["experiment"] == experiment and r["axis"] == a
                           and r["controller"] == PROPOSED), None)
            lines.append(f"{ctx.short(PROPOSED)} failed on axis {a}: {failed.get('error', 'no result')}" if failed
                         else f"no {ctx.short(PROPOSED)} run on axis {a}")
            continue
        wins.append((a, ours, base, best))
    if len(axes) == 1 and wins:
        a, ours, base, best = wins[0]
        if base is None:
            return f"{ctx.short(PROPOSED)}: {fmt(ours['e_rms_permille'])} ‰ RMS ({fmt(ours['e_rms_nm'])} nm), " \
                   f"{fmt(ours['e_max_permille'])} ‰ max; no baseline result to compare with."
        if best is ours:
            return (f"{ctx.short(PROPOSED)} has the lowest error: {fmt(ours['e_rms_permille'])} ‰ RMS "
                    f"({fmt(ours['e_rms_nm'])} nm), {fmt(ours['e_max_permille'])} ‰ max; "
                    f"{ratio_phrase(ours['e_rms_permille'], base['e_rms_permille'])} the best baseline, "
                    f"{ctx.label(base['controller'])}, at {fmt(base['e_rms_permille'])} ‰.")
        return (f"{ctx.label(best['controller'])} has the lowest error here: {fmt(best['e_rms_permille'])} ‰ RMS "
                f"against {fmt(ours['e_rms_permille'])} ‰ for {ctx.short(PROPOSED)} "
                f"({ratio_phrase(ours['e_rms_permille'], best['e_rms_permille'])} it).")
    lost = [(a, best) for a, ours, base, best in wins if best is not ours]
    if wins:
        rms = [w[1]["e_rms_permille"] for w in wins]
        ratios = [w[2]["e_rms_permille"] / w[1]["e_rms_permille"] for w in wins
                  if w[2] is not None and w[1]["e_rms_permille"] > 0]
        span = (f"{fmt(min(rms))}–{fmt(max(rms))}" if len(rms) > 1 and fmt(min(rms)) != fmt(max(rms))
                else fmt(rms[0]))
        if not lost:
            parts.append(f"On every axis ({', '.join(w[0] for w in wins)}) {ctx.short(PROPOSED)} has the lowest "
                         f"error: {span} ‰ RMS" + (f", {fmt(min(ratios))}–{fmt(max(ratios))}× below the best baseline"
                                                  if ratios else "") + ".")
        else:
            parts.append(f"{ctx.short(PROPOSED)}: {span} ‰ RMS; beaten on axis "
                         + ", ".join(f"{a} by {ctx.label(b['controller'])} ({fmt(b['e_rms_permille'])} ‰)"
                                     for a, b in lost) + ".")
    return " ".join(parts + [s + "." for s in lines])


# ------------------------------------------------------------------------------------------------
# experiments: one subsection each
# ------------------------------------------------------------------------------------------------
def _describe(cfg: dict) -> str:
    ref = cfg.get("reference") or {}
    kind = ref.get("kind")
    if kind == "sine":
        what = (f"biased sinusoid, {fmt(ref.get('frequency_hz'))} Hz, {fmt(ref.get('span_um'))} µm span from "
                f"{fmt(ref.get('bias_um'))} µm")
    elif kind == "multi":
        what = f"the seed's multi-frequency shape, A = {fmt(ref.get('amplitude_um'))} µm above {fmt(ref.get('bias_um'))} µm"
    elif kind == "transient":
        what = (f"transient test: the stage rests at 0 while x_d = {fmt(ref.get('mean_um'))} µm + "
                f"{fmt(ref.get('amplitude_um'))} µm sin(2π {fmt(ref.get('frequency_hz'))} Hz t)")
    else:
        what = str(kind or "reference")
    axes = cfg.get("axes") or ["x"]
    dur, win = cfg.get("duration_s"), cfg.get("window_s")
    timing = (f"; {fmt(dur * 1e3)} ms run, errors over the last {fmt(win * 1e3)} ms" if isinstance(dur, (int, float))
              and isinstance(win, (int, float)) else "")
    phase = cfg.get("phase_deg") or {}
    ph = "".join(f", axis {a} shifted by {fmt(v)}°" for a, v in phase.items())
    return f"Reference: {what}; axes {', '.join(axes)}{ph}{timing}."


def _run_table(ctx: ReportContext, experiment: str) -> Table:
    axes = ctx.axes(experiment)
    multi = len(axes) > 1
    header = (["controller"] + (["axis"] if multi else []) +
              ["RMS [‰]", "max [‰]", "RMS [nm]", "max [nm]", "RMS on y [‰]", "std Δu [mV]"])
    rows, bold = [], set()
    for a in axes:
        recs = [r for r in ctx.records if r["experiment"] == experiment and r["axis"] == a]
        best = _best(ctx.ok(experiment, a))
        for c in ctx.controllers:
            r = next((x for x in recs if x["controller"] == c), None)
            if r is None:
                continue
            lead = [ctx.label(c)] + ([a] if multi else [])
            if r.get("status") != "ok" or r.get("e_rms_permille") is None:
                rows.append(lead + ["failed"] + [""] * 5)
                continue
            if r is best:
                bold.add((len(rows), len(lead)))
            rows.append(lead + [fmt(r.get(k)) for k in ("e_rms_permille", "e_max_permille", "e_rms_nm", "e_max_nm",
                                                         "e_rms_permille_measured", "du_std_mV")])
    return Table(tuple(header), tuple(map(tuple, rows)), bold=frozenset(bold), left=2 if multi else 1,
                 caption="Over the evaluation window, on the true displacement (y: the sensor reading); "
                         "the lowest RMS is bold.")


def _tracking_figure(ctx: ReportContext, experiment: str) -> Figure | None:
    f = ctx.figure(f"tracking-{experiment}")
    if f is None:
        return None
    ctrls = ", ".join(ctx.label(c) for c in ctx.controllers)
    alt = (f"Two rows of plots for experiment {experiment}: on top the reference (dashed) and the displacement of "
           f"{ctrls} over the run, the evaluation window shaded; below, the tracking error x − x_d in nm over "
           "the window" + (", one column per axis." if len(ctx.axes(experiment)) > 1 else "."))
    caption = "Tracking (top) and tracking error over the evaluation window (bottom)."
    rs = ctx.ok(experiment, "x") or ctx.ok(experiment)
    ours = next((r for r in rs if r["controller"] == PROPOSED), None)
    base = _best([r for r in rs if r["controller"] != PROPOSED])
    if ours is not None and base is not None:
        caption += (f" Look at the lower panel: the {ctx.short(PROPOSED)} error stays within ±{fmt(ours['e_max_nm'])} nm, "
                    f"the best baseline's ({ctx.label(base['controller'])}) within ±{fmt(base['e_max_nm'])} nm.")
    return Figure(f, alt, caption)


def _control_figure(ctx: ReportContext, experiment: str) -> Figure | None:
    f = ctx.figure(f"control-{experiment}")
    if f is None:
        return None
    rs = ctx.ok(experiment, ctx.axes(experiment)[0])
    smooth = ", ".join(f"{ctx.label(r['controller'])} {fmt(r.get('du_std_mV'))} mV" for r in rs
                       if r.get("du_std_mV") is not None)
    ours = next((r for r in rs if r["controller"] == PROPOSED), None)
    gain = (f"; {ctx.short(PROPOSED)}'s adaptive gain K̂ averages {fmt(ours['k_hat_mean'])} m/s² and ends at "
            f"{fmt(ours['k_hat_final'])} m/s²" if ours is not None and ours.get("k_hat_mean") is not None else "")
    return Figure(f, f"Control voltage u of every controller over experiment {experiment}, and below it the adaptive "
                     "gain K̂ of AISMC over time.",
                  f"Control voltage and adaptive gain. Look for chattering in u: std of the voltage steps over the "
                  f"window {smooth}{gain}.")


def experiment_sections(ctx: ReportContext) -> list:
    out = []
    for name in ctx.experiments:
        cfg = ctx.experiment_config(name)
        side = [Para(tracking_reading(ctx, name), role="reading"), _run_table(ctx, name)]
        fig = _tracking_figure(ctx, name)
        blocks = [Para(_describe(cfg), role="note")] if cfg else []
        role = "stack" if len(ctx.axes(name)) > 1 else ""
        blocks.append(Side((fig,) if fig is not None else (), tuple(side), role=role))
        ctl = _control_figure(ctx, name)
        if ctl is not None:
            blocks.append(Fold("Control voltage and adaptive gain", (ctl,)))
        out.append(Section(f"exp-{name}", name, tuple(blocks), level=3))
    return out


def _experiments_body(ctx: ReportContext) -> list:
    subs = experiment_sections(ctx)
    if not subs:
        return []
    return [Para("Every controller runs on the same plant with the same sensor-noise draw; errors are measured on the "
                 "true displacement over each experiment's evaluation window, in per mille of the reference's "
                 "peak-to-peak range (METHOD §6.2).", role="note")] + subs


def _experiments_findings(ctx: ReportContext) -> list:
    out = []
    name = _headline_experiment(ctx)
    if name is not None:
        h = headline(ctx.records, name)
        ours, lbl = ctx.short(PROPOSED), ctx.label(h["best_baseline"])
        if h["ratio"] >= 1:
            verdict = f"{ours}'s RMS error is **{fmt(h['ratio'])}× smaller**"
        else:
            verdict = f"{ours}'s RMS error is **{fmt(1 / h['ratio'])}× larger**"
        out.append(f"**{name} (axis x):** {ours} tracks with **{fmt(h['aismc_rms'])} ‰ RMS** "
                   f"({fmt(h['aismc_rms_nm'])} nm) and {fmt(h['aismc_max'])} ‰ max error; the best baseline, {lbl}, "
                   f"has {fmt(h['baseline_rms'])} ‰ RMS and {fmt(h['baseline_max'])} ‰ max: {verdict}.")
    runs = [(e, a) for e in ctx.experiments for a in ctx.axes(e)]
    compared, lost, ours_rms = 0, [], []
    for e, a in runs:
        rs = ctx.ok(e, a)
        ours = next((r for r in rs if r["controller"] == PROPOSED), None)
        if ours is None or len(rs) < 2:
            continue
        compared += 1
        ours_rms.append((ours["e_rms_permille"], e, a, ours))
        best = _best(rs)
        if best is not ours:
            lost.append((e, a, best, ours))
    if compared:
        where = ("; it is beaten in " + ", ".join(
            f"{e}{'' if a == 'x' else f' ({a})'} by {ctx.label(b['controller'])} ({fmt(b['e_rms_permille'])} vs "
            f"{fmt(o['e_rms_permille'])} ‰)" for e, a, b, o in lost)) if lost else ""
        worst = max(ours_rms, key=lambda w: w[0])
        out.append(f"{ctx.short(PROPOSED)} has the lowest RMS error in **{compared - len(lost)} of {compared}** runs "
                   f"(experiment × axis){where}. Its largest error is in {worst[1]}"
                   f"{'' if worst[2] == 'x' else f' ({worst[2]})'}: {fmt(worst[0])} ‰ RMS, "
                   f"{fmt(worst[3]['e_max_permille'])} ‰ max ({fmt(worst[3]['e_max_nm'])} nm).")
    failed = [r for r in ctx.records if r.get("status") != "ok"]
    if failed:
        out.append(f"**{len(failed)} run{'s' if len(failed) > 1 else ''} failed:** " + "; ".join(
            f"{ctx.label(r['controller'])} in {r['experiment']} ({r['axis']}): {r.get('error', 'failed')}"
            for r in failed[:4]) + ("; …" if len(failed) > 4 else "") + ".")
    return out


def _comparison_table(ctx: ReportContext, metrics: tuple, caption: str, bold: bool = True,
                      ablation: bool = True) -> Table:
    """one row per experiment and axis, one column per controller, cells 'a / b'"""
    ctrls = ctx.controllers
    rows, cells = [], set()
    for e in ctx.experiments:
        for a in ctx.axes(e):
            best = _best(ctx.ok(e, a))
            row = [e, a]
            for c in ctrls:
                r = next((x for x in ctx.records if (x["experiment"], x["axis"], x["controller"]) == (e, a, c)), None)
                if r is None:
                    row.append("")
                elif r.get("status") != "ok" or r.get(metrics[0]) is None:
                    row.append("failed")
                else:
                    if bold and r is best:
                        cells.add((len(rows), len(row)))
                    row.append(" / ".join(fmt(r.get(m)) for m in metrics))
            rows.append(tuple(row))
    header = ["experiment", "axis"] + [ctx.label(c) for c in ctrls]
    extra = ablation_column(ctx.metrics) if ablation else None
    if extra is not None:  # the extra AISMC column of [compare] (not a baseline: never bold)
        header.append(f"{extra[1].split(' (')[0]} (ablation)")  # its full name is in the caption
        rows = [row + (run_cell(extra[2].get((row[0], row[1])), metrics),) for row in rows]
    return Table(tuple(header), tuple(rows), caption=caption, bold=frozenset(cells), left=2)



def comparison_block(ctx: ReportContext) -> Table:
    """the headline comparison table (RMS / max per mille of every run)"""
    col = ablation_column(ctx.metrics)
    ablation = f"; the ablation column is {col[1]} (section “METHOD as written, side by side”)" if col else ""
    return _comparison_table(ctx, ("e_rms_permille", "e_max_permille"),
                             "Tracking error RMS / max [‰ of the reference range] on the true displacement over "
                             f"each evaluation window; the lowest RMS of a row is bold{ablation}. For scale: the paper "
                             "reports about 4.6 ‰ on the multi-frequency trajectory on its hardware.")


def _experiments_appendix(ctx: ReportContext) -> list:
    if not ctx.records:
        return []
    out = [Fold("Tracking error in nm, every run",
                (_comparison_table(ctx, ("e_rms_nm", "e_max_nm"), "RMS / max [nm] on the true displacement."),)),
           Fold("Tracking error on the measured output y",
                (_comparison_table(ctx, ("e_rms_permille_measured", "e_max_permille_measured"),
                                   "RMS / max [‰] of r − y: the sensor reading (noise, lag, quantisation) is what "
                                   "a lab experiment sees.", bold=False),))]
    rows = []
    for r in ctx.records:
        if r.get("status") != "ok":
            continue
        sat = r.get("saturation_s")
        rows.append((r["experiment"], r["axis"], ctx.label(r["controller"]), fmt(r.get("du_std_mV")),
                     fmt(r.get("u_tv_V")), fmt(r.get("k_hat_mean")), fmt(r.get("k_hat_final")),
                     fmt(sat * 1e3 if isinstance(sat, (int, float)) else None)))
    out.append(Fold(f"Control smoothness and adaptive gain ({len(rows)} runs)", (Table(
        ("experiment", "axis", "controller", "std Δu [mV]", "total variation of u [V]", "mean K̂ [m/s²]",
         "final K̂ [m/s²]", "saturated [ms]"), tuple(rows), left=3,
        caption="Standard deviation and total variation of the voltage steps over the window; K̂ only for AISMC; "
                "saturated: time the applied voltage sits at a limit over the run."),)))
    des = ctx.designs or {}
    if des:
        drows = tuple((k, v.get("controller", ""), v.get("error") or "ok") for k, v in des.items())
        out.append(Fold("Controller designs", (Table(("design", "controller", "status"), drows, left=3,
                                                     caption="Every design uses the design model; gains in "
                                                             "designs.json."),)))
    return out


register_section(ReportSection("experiments", "Experiments", 20, body=_experiments_body,
                               findings=_experiments_findings, appendix=_experiments_appendix))


# ------------------------------------------------------------------------------------------------
# the finite-time transient test
# ------------------------------------------------------------------------------------------------
def _transient_records(ctx: ReportContext) -> list:
    return [r for r in ctx.records if "settling_ms" in r and r.get("status") == "ok"]


def _settle(r) -> str:
    return f"{fmt(r['settling_ms'])} ms" if r.get("settling_ms") is not None else "not settled"


def _transient_findings(ctx: ReportContext) -> list:
    tr = _transient_records(ctx)
    ours = [r for r in tr if r["controller"] == PROPOSED]
    if not ours:
        return []
    base = [r for r in tr if r["controller"] != PROPOSED]
    settled = [r for r in base if r.get("settling_ms") is not None]
    fastest = min(settled, key=lambda r: r["settling_ms"]) if settled else None
    others = (f"; the fastest baseline, {ctx.label(fastest['controller'])}, takes {fmt(fastest['settling_ms'])} ms"
              if fastest else ("; no baseline settles within the run" if base else ""))
    mode = ", ".join(f"{_settle(r)} ({r['experiment']})" for r in ours)
    start = (ctx.experiment_config(ours[0]["experiment"]).get("reference") or {}).get("mean_um")
    where = f"x_d(0) = {fmt(start)} µm" if isinstance(start, (int, float)) else "the reference far away"
    return [f"**Transient test** (the stage at rest at 0, {where}): {ctx.short(PROPOSED)} settles to 100 nm in "
            f"{mode}{others}."]


def _transient_table(ctx: ReportContext, tr: list, compact: bool) -> Table:
    """|e| at fixed times and settling; ``compact``: AISMC once per experiment (mode), each baseline
    once (a baseline does not depend on the AISMC mode: its runs in the transient experiments agree)"""
    keys = [k for k in tr[0] if re.fullmatch(r"e_[0-9.]+ms_nm", k)]
    if compact:
        seen, rows_in = set(), []
        for r in tr:
            key = (r["experiment"], r["controller"]) if r["controller"] == PROPOSED else r["controller"]
            if key not in seen:
                seen.add(key)
                rows_in.append(r)
    else:
        rows_in = tr
    extra = () if compact else ("peak u [V]", "TV of u, 10 ms [V]")
    header = ("run", *[f"|e| {k[2:-5]} ms [nm]" for k in keys], "settled [ms]", *extra)
    rows, bold = [], set()
    for r in rows_in:
        if compact and r["controller"] != PROPOSED:
            name = ctx.label(r["controller"])
        else:
            name = f"{ctx.short(r['controller'])}, {r['experiment']}"
        rows.append((name, *[fmt(r.get(k)) for k in keys],
                     fmt(r["settling_ms"]) if r.get("settling_ms") is not None else "no",
                     *([fmt(r.get("u_peak_V")), fmt(r.get("effort_tv_V"))] if not compact else [])))
    settled = [i for i, r in enumerate(rows_in) if r.get("settling_ms") is not None]
    if settled:
        bold.add((min(settled, key=lambda i: rows_in[i]["settling_ms"]), 1 + len(keys)))
    caption = ("|e| = |x − x_d| at fixed times after the start, and the time after which it stays below 100 nm "
               "('no': not within the run); the fastest settling is bold."
               + (" Baselines once: they do not depend on the AISMC mode." if compact else ""))
    return Table(header, tuple(rows), bold=frozenset(bold), left=1, caption=caption)


def _transient_body(ctx: ReportContext) -> list:
    tr = _transient_records(ctx)
    if not tr:
        return []
    note = Para("The stage starts at rest at x = 0 while the reference starts far away (METHOD §6.1); AISMC runs in "
                "each of its nominal modes (one experiment each), the baselines as in every experiment.", role="note")
    reading = Para(" ".join(_transient_findings(ctx)).replace("**", ""), role="reading")
    table = _transient_table(ctx, tr, compact=True)
    f = ctx.figure("transient")
    if f is None:
        return [note, reading, table]
    fig = Figure(f, "Absolute tracking error on a log scale over the first 20 ms of the transient test, one curve "
                    "per controller and AISMC mode; a dotted line marks the 100 nm settling band and a dashed one "
                    "the fixed final time T_f.",
                 "Where a curve drops below the dotted 100 nm line for good is its settling time; the fixed-time "
                 "mode aims to reach the band by T_f.")
    return [note, Side((fig,), (reading, table))]


def _transient_appendix(ctx: ReportContext) -> list:
    tr = _transient_records(ctx)
    if not tr:
        return []
    return [Fold(f"Transient test, every run ({len(tr)})", (_transient_table(ctx, tr, compact=False),))]


register_section(ReportSection("transient", "Finite-time transient test", 30, body=_transient_body,
                               findings=_transient_findings, appendix=_transient_appendix))


# ------------------------------------------------------------------------------------------------
# identification
# ------------------------------------------------------------------------------------------------
def _ident(ctx: ReportContext) -> dict:
    return ctx.metrics.get("identification") or {}


def _validation(ident: dict):
    recs = ident.get("records") or {}
    val = [(n, v) for n, v in recs.items() if v.get("role") == "validation"]
    return val[0] if val else (next(iter(recs.items())) if recs else None)


def _ident_findings(ctx: ReportContext) -> list:
    ident = _ident(ctx)
    if ident.get("design_model") == "nominal":
        return ["Every controller is designed from the plant's nominal model (no identification)."]
    v = _validation(ident)
    if v is None:
        return []
    name, rec = v
    role = "validation record" if rec.get("role") == "validation" else "record"
    return [f"**Identification:** the design model ({ident.get('family')}, {ident.get('dynamics')} dynamics, fitted "
            f"on {ident.get('design_record')}) reproduces the {role} {name} with {fmt(rec.get('model_rms_nm'))} nm "
            f"RMS error ({fmt(rec.get('model_rms_permille'))} ‰ of its range)."]


def _ident_body(ctx: ReportContext) -> list:
    ident = _ident(ctx)
    recs = ident.get("records") or {}
    if not recs:
        return [Para(_ident_findings(ctx)[0], role="reading")] if ident.get("design_model") == "nominal" else []
    out = [Para(f"One {ident.get('family', '')} model ({ident.get('dynamics', '')} dynamics) is fitted to the "
                f"{ident.get('design_record')} record of the plant (axis x, full realism) and checked on the other "
                "record(s); every controller is designed from it, never from the true parameters.", role="note")]
    for name, v in recs.items():
        table = Table(("record", name), (
            ("role", "fitted" if v.get("role") == "fit" else str(v.get("role", ""))),
            ("u range [V]", f"{fmt(v['u_range_V'][0])} – {fmt(v['u_range_V'][1])}"),
            ("y range [µm]", f"{fmt(v['y_range_um'][0])} – {fmt(v['y_range_um'][1])}"),
            ("model error RMS [nm]", fmt(v.get("model_rms_nm"))),
            ("model error RMS [‰ of the y range]", fmt(v.get("model_rms_permille"))),
            ("model error max [nm]", fmt(v.get("model_max_nm")))), left=1)
        reading = Para(f"{'Fit' if v.get('role') == 'fit' else 'Validation'}: the free-run model misses the measured "
                       f"record by {fmt(v.get('model_rms_nm'))} nm RMS, {fmt(v.get('model_max_nm'))} nm at worst "
                       "(sensor noise included).", role="reading")
        f = ctx.figure(f"identification-{name}")
        side = (reading, table)
        if f is None:
            out += list(side)
            continue
        fig = Figure(f, f"Open-loop record {name}: on the left the measured and the model hysteresis loop "
                        "(displacement against DAC voltage); on the right the displacement over time and, below it, "
                        "the model error in nm.",
                     f"{'Fitted record' if v.get('role') == 'fit' else 'Validation record'} {name} (the paper's "
                     "Figs. 2–3): the dashed model should lie on the grey measurement, in the loop and over time.")
        out.append(Section(f"ident-{name}", f"Record {name}", (Side((fig,), side, role="wide"),), level=3))
    return out


def _ident_appendix(ctx: ReportContext) -> list:
    mod = _ident(ctx).get("model") or {}
    if not mod.get("identified"):
        return []
    rows = []
    for k, v in mod["identified"].items():
        tv = (mod.get("true") or {}).get(k)
        dev = (v / tv - 1) * 100 if tv not in (None, 0) else None
        rows.append((k, fmt(v, 4), fmt(tv, 4), fmt(dev)))
    for k, unit in (("dead_time", "s"), ("noise_rms", "m"), ("offset", "m")):
        if k in mod:
            rows.append((f"{k} [{unit}]", fmt(mod[k], 4), "", ""))
    return [Fold("Identified design model against the true plant", (Table(
        ("invariant", "identified (design model)", "true plant", "deviation [%]"), tuple(rows),
        caption="Mass-normalised invariants (METHOD §1.3) against the true, mismatched plant, which no controller "
                "sees."),))]


register_section(ReportSection("identification", "Identification", 40, body=_ident_body, findings=_ident_findings,
                               appendix=_ident_appendix))
