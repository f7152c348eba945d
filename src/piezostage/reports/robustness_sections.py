"""The report's "Robustness" section (issue 10): every controller on the same uncertain plants, the
payload sweep and the grip-and-release experiment, and the region the AISMC design guarantees.

Reads ``metrics.json["robustness"]`` (written by :mod:`piezostage.experiments.robustness`) and the
records of the suite's ``payload-*`` and contact experiments; every sentence is computed from them.
"""

from __future__ import annotations

from .document import Figure, Para, Section, Side, Table
from .robustness_figures import payload_points
from .sections import PROPOSED, ReportContext, ReportSection, fmt, register_section

__all__ = []


def _robustness(ctx: ReportContext) -> dict:
    return ctx.metrics.get("robustness") or {}


def _set_text(rb: dict) -> str:
    spreads = []
    for part in str(rb.get("uncertainty", "")).split(","):
        name, _, rest = part.partition("=")
        value, _, dist = rest.partition(":")
        if name:
            spreads.append(f"{name} ±{fmt(100 * float(value))} %" + (f" ({dist})" if dist and dist != "uniform" else ""))
    return (f"{rb.get('draws')} true plants drawn uniformly in " + ", ".join(spreads)
            + f" around the plant's nominal model (seed {rb.get('seed')}), the plant's realism otherwise")


def _contact_experiments(ctx: ReportContext) -> list:
    return [n for n in ctx.experiments if any(r.get("contact_fraction") is not None for r in ctx.ok(n))]


def _robust_sentence(ctx: ReportContext) -> str | None:
    rb = _robustness(ctx)
    ours = (rb.get("controllers") or {}).get(PROPOSED) or {}
    if ours.get("median") is None:
        return None
    others = [(c, e) for c, e in (rb.get("controllers") or {}).items() if c != PROPOSED and e.get("worst") is not None]
    tail = ""
    if others:
        c, e = min(others, key=lambda ce: ce[1]["worst"])
        tail = f"; the best baseline's worst case, {ctx.label(c)}, is {fmt(e['worst'])} ‰"
    return (f"**Robustness** over {rb['draws']} uncertain plants: {ctx.short(PROPOSED)} median "
            f"{fmt(ours['median'])} ‰, worst {fmt(ours['worst'])} ‰ ({ours['above_limit']} draw"
            f"{'s' if ours['above_limit'] != 1 else ''} above {fmt(rb['limit_permille'])} ‰, "
            f"{ours['failed']} failed, {ours.get('tripped', 0)} supervisor trips){tail}.")


def _payload_sentence(ctx: ReportContext) -> str | None:
    pts = payload_points(ctx.records).get(PROPOSED)
    if not pts:
        return None
    top = max(pts)
    if top[1] is None or min(pts)[1] is None:
        return f"**Payload** of ×{fmt(top[0])} the moving mass: the {ctx.short(PROPOSED)} run failed."
    return (f"**Payload** mounted after the design, up to ×{fmt(top[0])} the moving mass: "
            f"{ctx.short(PROPOSED)}'s RMS error on the multi-frequency reference goes from {fmt(min(pts)[1])} ‰ "
            f"(×{fmt(min(pts)[0])}) to {fmt(top[1])} ‰.")


def _payload_reading(ctx: ReportContext) -> str | None:
    """the proposed controller's sentence and the controller the payload hurts most"""
    first = _payload_sentence(ctx)
    if first is None:
        return None
    growth = []
    for c, pts in payload_points(ctx.records).items():
        if c != PROPOSED and pts[0][1] and pts[-1][1] is not None:
            growth.append((pts[-1][1] / pts[0][1], c, pts))
        elif c != PROPOSED and pts[0][1] and pts[-1][1] is None:
            growth.append((float("inf"), c, pts))
    if not growth:
        return first
    g, c, pts = max(growth, key=lambda x: x[0])
    end = "fails" if pts[-1][1] is None else f"goes from {fmt(pts[0][1])} to {fmt(pts[-1][1])} ‰ ({fmt(g)}×)"
    return first.rstrip(".") + f"; the baseline the payload hurts most, {ctx.label(c)}, {end} at ×{fmt(pts[-1][0])}."


def _contact_sentence(ctx: ReportContext, n: str) -> str | None:
    r = next((r for r in ctx.ok(n, "x") if r["controller"] == PROPOSED), None)
    if r is None or r.get("contact_rms_permille") is None:
        return None
    return (f"**Contact** with an object ({n}): {ctx.short(PROPOSED)} has {fmt(r['contact_rms_permille'])} ‰ "
            f"RMS error over the contact phase ({fmt(100 * r['contact_fraction'])} % of the window).")


def _reading(sentence: str | None) -> tuple:
    """the summary's sentence as the one-line reading of its section"""
    return (Para(sentence.replace("**", ""), role="reading"),) if sentence else ()


def _findings(ctx: ReportContext) -> list:
    out = [_robust_sentence(ctx), _payload_sentence(ctx)] + [_contact_sentence(ctx, n) for n in _contact_experiments(ctx)]
    return [s for s in out if s]


def _distribution(ctx: ReportContext) -> list:
    rb = _robustness(ctx)
    ctrls = rb.get("controllers") or {}
    if not ctrls:
        return []
    rows, bold = [], set()
    ok = {c: e for c, e in ctrls.items() if e.get("worst") is not None}
    best = min(ok, key=lambda c: ok[c]["worst"]) if ok else None
    for c in ctx.controllers + [c for c in ctrls if c not in ctx.controllers]:
        e = ctrls.get(c)
        if e is None:
            continue
        if e.get("error"):
            rows.append((ctx.label(c), "failed: " + e["error"], "", "", "", "", ""))
            continue
        if c == best:
            bold.add((len(rows), 3))
        rows.append((ctx.label(c), fmt(e["median"]), fmt(e["q95"]), fmt(e["worst"]), str(e["above_limit"]),
                     str(e["failed"]), str(e.get("tripped", "–"))))
    table = Table(("controller", "median [‰]", "95 % [‰]", "worst [‰]", f"> {fmt(rb['limit_permille'])} ‰",
                   "failed", "supervisor trips"), tuple(rows), bold=frozenset(bold), left=1,
                  caption=f"RMS error over the last {fmt(rb['window_s'] * 1e3)} ms of {fmt(rb['duration_s'] * 1e3)} ms "
                          "of the multi-frequency reference, per draw; the lowest worst case is bold.")
    blocks = [Para(f"Every controller, as designed for the study, runs on the same {_set_text(rb)}: the same "
                   "plants and sensor noise for each.", role="note")]
    f = ctx.figure("robustness-cdf")
    fig = (Figure(f, "Empirical cumulative distribution of the per-draw RMS tracking error, one curve per controller, "
                     "log error axis, the accuracy limit as a dotted vertical line.",
                  "Share of the uncertain plants tracked within a given RMS error. A curve to the left is more "
                  "accurate; one that stays below 1 on the right has failed draws.") if f else None)
    blocks.append(Side((fig,) if fig else (), _reading(_robust_sentence(ctx)) + (table,)))
    return [Section("robust-distribution", "Uncertain plants", tuple(blocks), level=3)]


def _payload(ctx: ReportContext) -> list:
    pts = payload_points(ctx.records)
    if not pts:
        return []
    factors = sorted({p[0] for v in pts.values() for p in v})
    rows = []
    for c in ctx.controllers:
        if c in pts:
            by = {p[0]: p[1] for p in pts[c]}
            rows.append((ctx.label(c),) + tuple(fmt(by.get(f)) if f in by else "–" for f in factors))
    table = Table(("controller",) + tuple(f"×{fmt(f)}" for f in factors), tuple(rows), left=1,
                  caption="RMS error [‰] of the multi-frequency reference with a payload mounted after the design "
                          "(the moving mass relative to the stage's own).")
    f = ctx.figure("payload-sweep")
    fig = (Figure(f, "RMS tracking error against the moving mass relative to the stage's own, one line per controller, "
                     "log error axis; dotted: the maximum error.",
                  "The payload sweep: a flat line keeps its accuracy under the added mass.") if f else None)
    side = _reading(_payload_reading(ctx)) + (table,)
    return [Section("robust-payload", "Payload sweep", (Side((fig,) if fig else (), side),), level=3)]


def _contact(ctx: ReportContext) -> list:
    out = []
    for n in _contact_experiments(ctx):
        cfg = ctx.experiment_config(n)
        real = cfg.get("realism") or {}
        rows = []
        for r in ctx.ok(n, "x"):
            rows.append((ctx.label(r["controller"]), fmt(r.get("contact_rms_permille")), fmt(r.get("contact_max_permille")),
                         fmt(r["e_rms_permille"]), str(r.get("contact_engagements"))))
        table = Table(("controller", "RMS in contact [‰]", "max in contact [‰]", "RMS over the window [‰]",
                       "engagements"), tuple(rows), left=1,
                      caption="Errors over the samples of the window in which the stage touches the object, in ‰ of "
                              "the window's reference range.")
        note = Para(f"An elastic object of stiffness k_c = {fmt(real.get('contact_stiffness'))} k (damping "
                    f"{fmt(real.get('contact_damping', 0.0))} N·s/m) whose surface is at "
                    f"{fmt(1e6 * real['contact_position']) if 'contact_position' in real else 'the default'} µm: the "
                    "stage presses into it and leaves it on every cycle (the contact never pulls).", role="note")
        where = (f" The trajectory, with the object's surface drawn, is the figure of the experiment {n} in Experiments."
                 if ctx.figure(f"tracking-{n}") else "")
        note = Para(note.text + where, role="note")
        out.append(Section(f"robust-{n}", f"Contact: {n}", (note,) + _reading(_contact_sentence(ctx, n)) + (table,),
                           level=3))
    return out


def _region(ctx: ReportContext) -> list:
    rb = _robustness(ctx)
    region = ((rb.get("controllers") or {}).get(PROPOSED) or {}).get("guaranteed_region")
    if not rb:
        return []
    if not region:
        return [Section("robust-region", "Guaranteed region", (Para(
            f"The {ctx.short(PROPOSED)} design of this study states no guaranteed region (a design that measures one "
            "reports it in its gains as guaranteed_region, and it appears here).", role="note"),), level=3)]
    rows = tuple((str(k), fmt(v) if not isinstance(v, (list, tuple)) else ", ".join(fmt(x) for x in v))
                 for k, v in region.items())
    return [Section("robust-region", "Guaranteed region", (Table(("", "value"), rows, left=1, caption=(
        f"What the {ctx.short(PROPOSED)} design of this study guarantees, measured on its design model as "
        "`piezostage design` reports it (not assumed).")),), level=3)]


def _body(ctx: ReportContext) -> list:
    return _distribution(ctx) + _payload(ctx) + _contact(ctx) + _region(ctx)


register_section(ReportSection("robustness", "Robustness", 50, body=_body, findings=_findings))
