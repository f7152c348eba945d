"""The study report: ``report.html`` (self-contained: tables and figures embedded as base64 PNG, opens
from disk without a network) and ``report.md`` (the same tables, figures linked as files beside it).

:func:`write_report` takes the ``metrics.json`` and ``run.json`` documents the runner writes, so a
report can be rebuilt from a results folder alone (:func:`rebuild_report`).
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from pathlib import Path

from ..io import atomic_write_text
from .experiment_figures import LABELS
from .figures import CONTROLLER_COLORS

__all__ = ["write_report", "rebuild_report", "comparison_table", "headline"]

_CTRL = ("aismc", "pid", "smc", "smc-pi")


def _f(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (int, float)):
        a = abs(v)
        if a != 0 and (a < 10 ** -(digits - 1) or a >= 1e5):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}" if a < 10 ** digits else f"{v:.0f}"
    return str(v)


def _fixed(v) -> str:
    """table number: 2 decimals below 10, 1 below 100, none above (per mille and nm columns)"""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    a = abs(v)
    return f"{v:.2f}" if a < 10 else (f"{v:.1f}" if a < 100 else f"{v:.0f}")


def _controllers(records) -> list:
    present = {r["controller"] for r in records}
    return [c for c in _CTRL if c in present] + sorted(present - set(_CTRL))


def _groups(records) -> list:
    out = []
    for r in records:
        g = (r["experiment"], r["axis"])
        if g not in out:
            out.append(g)
    return out


def comparison_table(records, metrics=("e_rms_permille", "e_max_permille"), sep=" / ", *,
                     short: bool = False) -> tuple[list, list]:
    """(header, rows) of the comparison: one row per experiment and axis, one column per controller
    (``short``: the controller ids as header), cells 'rms / max'; a failed run shows 'failed'"""
    ctrls = _controllers(records)
    idx = {(r["experiment"], r["axis"], r["controller"]): r for r in records}
    header = ["experiment", "axis"] + [c if short else LABELS.get(c, c) for c in ctrls]
    rows = []
    for e, a in _groups(records):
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


def _best(records, e, a, metric="e_rms_permille"):
    vals = [(r[metric], r["controller"]) for r in records
            if r["experiment"] == e and r["axis"] == a and r.get(metric) is not None and r.get("status") == "ok"]
    return min(vals)[1] if vals else None


def headline(records, experiment: str = "multi") -> dict | None:
    """AISMC vs the best baseline on ``experiment`` (axis x): rms/max per mille and the ratio"""
    rs = [r for r in records if r["experiment"] == experiment and r["axis"] == "x" and r.get("status") == "ok"]
    ai = next((r for r in rs if r["controller"] == "aismc"), None)
    base = [r for r in rs if r["controller"] != "aismc" and r.get("e_rms_permille") is not None]
    if ai is None or not base:
        return None
    b = min(base, key=lambda r: r["e_rms_permille"])
    return {"experiment": experiment, "aismc_rms": ai["e_rms_permille"], "aismc_max": ai["e_max_permille"],
            "aismc_rms_nm": ai["e_rms_nm"], "aismc_max_nm": ai["e_max_nm"], "best_baseline": b["controller"],
            "baseline_rms": b["e_rms_permille"], "baseline_max": b["e_max_permille"],
            "ratio": b["e_rms_permille"] / ai["e_rms_permille"] if ai["e_rms_permille"] > 0 else math.inf}


# ------------------------------------------------------------------------------------------------
# tables shared by HTML and Markdown
# ------------------------------------------------------------------------------------------------
def _tables(metrics: dict, run: dict) -> list:
    """[(title, note, header, rows, highlight)] where highlight maps row index -> column to embolden"""
    recs = metrics.get("experiments", [])
    ctrls = _controllers(recs)
    out = []
    header, rows = comparison_table(recs)
    hl = {}
    for i, (e, a) in enumerate(_groups(recs)):
        b = _best(recs, e, a)
        if b in ctrls:
            hl[i] = 2 + ctrls.index(b)
    out.append(("Tracking error on the true displacement: RMS / max [‰ of the reference range]",
                "Over the evaluation window (the last part of each run); the best RMS of each row is bold. "
                "METHOD §6.2.", header, rows, hl))
    header, rows = comparison_table(recs, ("e_rms_nm", "e_max_nm"))
    out.append(("Tracking error: RMS / max [nm]", "Absolute values of the table above.", header, rows, hl))
    header, rows = comparison_table(recs, ("e_rms_permille_measured", "e_max_permille_measured"))
    out.append(("Tracking error on the measured y: RMS / max [‰]",
                "The sensor reading (noise, lag, quantisation) is what an experiment sees.", header, rows, {}))
    # smoothness and gain
    h = ["experiment", "axis", "controller", "std Δu [mV]", "total variation [V]", "mean K̂ [m/s²]",
         "final K̂ [m/s²]", "saturated [ms]"]
    rows = []
    for r in recs:
        if r.get("status") != "ok":
            continue
        rows.append([r["experiment"], r["axis"], LABELS.get(r["controller"], r["controller"]), _fixed(r.get("du_std_mV")),
                     _fixed(r.get("u_tv_V")), _fixed(r.get("k_hat_mean")), _fixed(r.get("k_hat_final")),
                     _fixed((r.get("saturation_s") or 0.0) * 1e3)])
    out.append(("Control smoothness and adaptive gain",
                "std and total variation of the voltage increments over the window; K̂ only for AISMC; "
                "saturated = time the applied voltage sits at a limit over the run (after the first controller "
                "output).", h, rows, {}))
    # transient
    tr = [r for r in recs if "settling_ms" in r and r.get("status") == "ok"]
    if tr:
        keys = [k for k in tr[0] if re.fullmatch(r"e_[0-9.]+ms_nm", k)]
        h = ["experiment", "controller"] + [f"error at {k[2:-5]} ms [nm]" for k in keys] + ["settling to 100 nm [ms]",
                                                                                          "peak u [V]", "TV of u, 10 ms [V]"]
        rows = [[r["experiment"], LABELS.get(r["controller"], r["controller"])] + [_fixed(r.get(k)) for k in keys]
                + [_fixed(r.get("settling_ms")) if r.get("settling_ms") is not None else "not settled",
                   _fixed(r.get("u_peak_V")), _fixed(r.get("effort_tv_V"))] for r in tr]
        out.append(("Finite-time transient test", "The stage starts at rest at x = 0 while x_d(0) = 20 µm "
                    "(METHOD §6.1); AISMC in the lqr and the fixed_time nominal mode.", h, rows, {}))
    # identification
    ident = metrics.get("identification") or {}
    if ident.get("records"):
        h = ["record", "role", "u range [V]", "y range [µm]", "model error RMS [nm]", "RMS [‰ of range]", "max [nm]"]
        rows = [[n, v.get("role", ""), f"{_f(v['u_range_V'][0])} – {_f(v['u_range_V'][1])}",
                 f"{_f(v['y_range_um'][0])} – {_f(v['y_range_um'][1])}", _f(v.get("model_rms_nm")),
                 _f(v.get("model_rms_permille")), _f(v.get("model_max_nm"))]
                for n, v in ident["records"].items()]
        out.append(("Identification: free-run model vs measured record",
                    f"One {ident.get('family', '')} model ({ident.get('dynamics', '')} dynamics) fitted in "
                    f"{_f((run.get('timings') or {}).get('identification_fit_s'))} s to the "
                    f"{ident.get('design_record')} record on the full-realism plant "
                    "(axis x) and validated on the other; every controller is designed from it.", h, rows, {}))
        mod = ident.get("model") or {}
        if mod.get("identified"):
            h = ["invariant", "identified (design model)", "true plant", "deviation [%]"]
            rows = []
            for k, v in mod["identified"].items():
                tv = mod.get("true", {}).get(k)
                dev = (v / tv - 1) * 100 if tv not in (None, 0) else None
                rows.append([k, _f(v, 4), _f(tv, 4), _f(dev, 3)])
            for k in ("dead_time", "noise_rms", "offset"):
                if k in mod:
                    rows.append([k + {"dead_time": " [s]", "noise_rms": " [m]", "offset": " [m]"}[k], _f(mod[k], 4), "", ""])
            out.append(("Identified design model", "Mass-normalised invariants (METHOD §1.3) against the true "
                        "(mismatched) plant, which no controller sees.", h, rows, {}))
    # designs
    des = run.get("designs") or {}
    if des:
        h = ["design", "time [s]", "status"]
        rows = [[k, _f(v.get("seconds")), v.get("error") or "ok"] for k, v in des.items()]
        out.append(("Controller designs", "Every design uses the identified model (gains in run.json).", h, rows, {}))
    # timings
    tm = run.get("timings") or {}
    if tm:
        h = ["phase", "time [s]"]
        rows = [[k.removesuffix("_s"), _f(v)] for k, v in tm.items() if not isinstance(v, dict)]
        rows += [[f"  {k}", _f(v)] for k, v in (tm.get("experiment_s") or {}).items()]
        out.append(("Timings", f"jobs = {run.get('jobs')}, {run.get('cpus')} CPUs.", h, rows, {}))
    return out


_FIG_ORDER = ("comparison", "identification-", "tracking-multi", "control-multi", "transient", "tracking-", "control-")


def _fig_sort(names) -> list:
    def key(n):
        for i, p in enumerate(_FIG_ORDER):
            if n.startswith(p):
                return (i, n)
        return (len(_FIG_ORDER), n)

    return sorted(dict.fromkeys(names), key=key)


def _caption(name: str) -> str:
    stem = name.removesuffix(".png")
    if stem == "comparison":
        return "RMS and maximum tracking error of every controller in every experiment (log scale)."
    if stem.startswith("identification-"):
        return (f"Open-loop record '{stem.removeprefix('identification-')}' on the plant: measured vs identified "
                "model (the paper's Figs. 2-3).")
    if stem == "transient":
        return "Finite-time transient test: |e| over the first 20 ms, AISMC in both nominal modes."
    if stem.startswith("tracking-"):
        return f"Experiment {stem.removeprefix('tracking-')}: tracking (top) and error over the evaluation window (bottom)."
    if stem.startswith("control-"):
        return f"Experiment {stem.removeprefix('control-')}: control voltage and adaptive gain."
    return stem


def _headline_text(metrics) -> str:
    h = headline(metrics.get("experiments", []))
    if h is None:
        return ""
    return (f"Multi-frequency trajectory (axis x): AISMC RMS error {h['aismc_rms']:.3g} ‰ "
            f"({h['aismc_rms_nm']:.3g} nm), max {h['aismc_max']:.3g} ‰ ({h['aismc_max_nm']:.3g} nm); best baseline "
            f"{LABELS.get(h['best_baseline'], h['best_baseline'])} {h['baseline_rms']:.3g} ‰ RMS / "
            f"{h['baseline_max']:.3g} ‰ max, "
            f"i.e. {h['ratio']:.3g}× larger RMS error. The paper reports about 4.6 ‰ on its hardware.")


_CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{font-size:1.2em;margin-top:1.8em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.6em 0;font-size:.88em}th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f4f4f4}td:first-child,th:first-child{text-align:left}.note{color:#555;font-size:.9em}
.headline{background:#fff7e6;border-left:4px solid #d62728;padding:.6em 1em}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #eee}figcaption{color:#555;font-size:.9em}
.key span{display:inline-block;margin-right:1.2em}.key i{display:inline-block;width:1.6em;height:.7em;margin-right:.3em}
code{background:#f4f4f4;padding:0 3px}
"""


def write_report(folder, *, metrics: dict, run: dict, figures: list) -> Path:
    """write report.html and report.md into ``folder``; ``figures`` are PNG file names in it"""
    folder = Path(folder)
    tables = _tables(metrics, run)
    figs = [f for f in _fig_sort(figures) if (folder / f).is_file()]
    title = f"piezostage reproduce{' --quick' if metrics.get('quick') else ''}: {metrics.get('suite', 'study')}"
    started = run.get("started", "")
    total = (run.get("timings") or {}).get("total_s")
    meta = (f"piezostage {metrics.get('version')} · started {started} · total {total:.1f} s" if isinstance(total, (int, float))
            else f"piezostage {metrics.get('version')}")
    head = _headline_text(metrics)

    # -- HTML
    h = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
         f"<style>{_CSS}</style></head><body>", f"<h1>{html.escape(title)}</h1>", f"<p class='note'>{html.escape(meta)}</p>",
         "<p>The study of <em>An adaptive integral sliding mode control approach for piezoelectric nano-manipulation "
         "with optimal transient performance</em> on the full-realism digital twin (METHOD §6): identification from the "
         "seed's two excitations, controller design from the identified model, tracking experiments, metrics.</p>"]
    if head:
        h.append(f"<p class='headline'>{html.escape(head)}</p>")
    h.append("<p class='key'>" + "".join(f"<span><i style='background:{CONTROLLER_COLORS.get(c, '#888')}'></i>"
                                          f"{html.escape(LABELS[c])}</span>" for c in _CTRL) + "</p>")
    for ttl, note, header, rows, hl in tables:
        h.append(f"<h2>{html.escape(ttl)}</h2><p class='note'>{html.escape(note)}</p><table><tr>"
                 + "".join(f"<th>{html.escape(str(c))}</th>" for c in header) + "</tr>")
        for i, row in enumerate(rows):
            cells = []
            for j, c in enumerate(row):
                txt = html.escape(str(c))
                cells.append(f"<td><b>{txt}</b></td>" if hl.get(i) == j else f"<td>{txt}</td>")
            h.append("<tr>" + "".join(cells) + "</tr>")
        h.append("</table>")
    if figs:
        h.append("<h2>Figures</h2>")
        for f in figs:
            data = base64.b64encode((folder / f).read_bytes()).decode("ascii")
            h.append(f"<figure><img alt='{html.escape(f)}' src='data:image/png;base64,{data}'>"
                     f"<figcaption>{html.escape(f)}: {html.escape(_caption(f))}</figcaption></figure>")
    h.append("<h2>Run</h2><p class='note'>Config, seeds, designs (gains) and timings are in <code>run.json</code>; "
             "all metrics in <code>metrics.json</code>. Same config and seeds give identical numbers.</p>")
    seeds = run.get("seeds")
    if seeds:
        h.append(f"<pre>{html.escape(json.dumps(seeds, indent=1))}</pre>")
    h.append("</body></html>")
    html_path = atomic_write_text(folder / "report.html", "\n".join(h) + "\n")

    # -- Markdown
    md = [f"# {title}", "", meta, ""]
    if head:
        md += [f"**{head}**", ""]
    for ttl, note, header, rows, hl in tables:
        md += [f"## {ttl}", "", note, "", "| " + " | ".join(map(str, header)) + " |",
               "|" + "|".join(["---"] * 2 + ["---:"] * (len(header) - 2)) + "|"]
        for i, row in enumerate(rows):
            md.append("| " + " | ".join(f"**{c}**" if hl.get(i) == j and c else str(c) for j, c in enumerate(row)) + " |")
        md.append("")
    if figs:
        md += ["## Figures", ""]
        for f in figs:
            md += [f"![{f}]({f})", "", f"*{_caption(f)}*", ""]
    md += ["Config, seeds, designs and timings: `run.json`; every metric: `metrics.json`.", ""]
    atomic_write_text(folder / "report.md", "\n".join(md))
    return html_path


def rebuild_report(folder) -> Path:
    """rewrite report.html / report.md of a results folder from its metrics.json and run.json"""
    folder = Path(folder)
    metrics = json.loads((folder / "metrics.json").read_text())
    run = json.loads((folder / "run.json").read_text())
    return write_report(folder, metrics=metrics, run=run, figures=sorted(p.name for p in folder.glob("*.png")))
