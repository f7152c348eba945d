"""The report's "Loop margins" section: each designed controller's loop on the plant (issue 13).

Reads ``metrics.json["loops"]`` (written by :mod:`piezostage.experiments.loops`): the margins of
the linearised sampled loop and, in the full study, of the loop measured on the plant by a
multisine injection, with the Bode and Nyquist figures.
"""

from __future__ import annotations

from pathlib import Path

from .document import Figure, Para, Section, Side, Table
from .sections import ReportContext, ReportSection, fmt, register_section

__all__ = []

_ROWS = (("gain margin [dB]", "gain_margin_db"), ("  at [Hz]", "phase_crossover_hz"),
         ("phase margin [°]", "phase_margin_deg"), ("  at [Hz]", "gain_crossover_hz"),
         ("peak sensitivity Ms", "peak_sensitivity"), ("bandwidth |T| −3 dB [Hz]", "bandwidth_hz"),
         ("bandwidth |S| −3 dB [Hz]", "sensitivity_bandwidth_hz"))


def _loops(ctx: ReportContext) -> list:
    return [e for e in (ctx.metrics.get("loops") or []) if "linearised" in e]


def _findings(ctx: ReportContext) -> list:
    loops = _loops(ctx)
    if not loops:
        return []
    parts = []
    for e in loops:
        lin = e["linearised"]
        txt = (f"{ctx.short(e['controller'])} {fmt(lin['gain_margin_db'])} dB / {fmt(lin['phase_margin_deg'])}°"
               + ("" if e.get("stable") else " (unstable)"))
        parts.append(txt)
    measured = [e for e in loops if e.get("measured")]
    tail = ""
    if measured:
        worst_gm = max(abs(e["measured"]["gain_margin_db"] - e["linearised"]["gain_margin_db"]) for e in measured
                       if e["measured"]["gain_margin_db"] is not None and e["linearised"]["gain_margin_db"] is not None)
        worst_pm = max(abs(e["measured"]["phase_margin_deg"] - e["linearised"]["phase_margin_deg"]) for e in measured
                       if e["measured"]["phase_margin_deg"] is not None and e["linearised"]["phase_margin_deg"] is not None)
        tail = (f"; measured on the plant by a multisine injection they agree within {fmt(worst_gm)} dB and "
                f"{fmt(worst_pm)}°")
    return ["**Loop margins** on the plant (gain / phase margin of the linearised sampled loop): "
            + ", ".join(parts) + tail + "."]


def _body(ctx: ReportContext) -> list:
    loops = _loops(ctx)
    if not loops:
        return []
    out = [Para("Each design's loop broken at the plant input, L = K P, about the middle of the reference band: the "
                "plant linearised (its small-signal hysteresis stiffness, amplifier, sensor, second mode and delay, "
                "sampled exactly) with the controller's own kernel linearised about the loop's equilibrium; in the full "
                "study also measured on the plant by a 5 mV multisine added to the controller's output, the way a real "
                "loop is measured.", role="note")]
    for e in loops:
        cols = ["", "linearised"] + (["measured"] if e.get("measured") else [])
        rows = []
        for label, key in _ROWS:
            row = [label, fmt(e["linearised"].get(key))]
            if e.get("measured"):
                row.append(fmt(e["measured"].get(key)))
            rows.append(tuple(row))
        table = Table(tuple(cols), tuple(rows), left=1)
        lin = e["linearised"]
        reading = Para(f"{ctx.label(e['controller'])}: gain margin {fmt(lin['gain_margin_db'])} dB at "
                       f"{fmt(lin['phase_crossover_hz'])} Hz, phase margin {fmt(lin['phase_margin_deg'])}° at "
                       f"{fmt(lin['gain_crossover_hz'])} Hz, Ms {fmt(lin['peak_sensitivity'])}; "
                       + ("closed loop stable" if e.get("stable") else "closed loop UNSTABLE")
                       + ("" if e.get("exact") else " (the kernel has a kink there: describing-function slope)") + ".",
                       role="reading")
        figs = e.get("figures") or {}
        mains = []
        if figs.get("bode") and ctx.figure(Path(figs["bode"]).stem):
            mains.append(Figure(figs["bode"], f"Bode plot of the {e['controller']} loop: |L|, arg L, |S| and |T| "
                                              "against frequency, linearised (lines) and measured (dots).",
                                "The dots should lie on the lines where they are drawn solid; faint dots have a low "
                                "signal-to-noise ratio."))
        if figs.get("nyquist") and ctx.figure(Path(figs["nyquist"]).stem):
            mains.append(Figure(figs["nyquist"], f"Nyquist plot of the {e['controller']} loop gain around -1 with "
                                                 "the unit circle and the modulus-margin circle.",
                                "The curve's distance to -1 is the modulus margin 1/Ms."))
        sid = "loop-" + "".join(ch if ch.isalnum() else "-" for ch in e["design"].lower()).strip("-")
        block = Side(tuple(mains), (reading, table), role="wide") if mains else None
        title = ctx.label(e["controller"]) + (f" ({e['design']})" if e["design"] != e["controller"] else "")
        out.append(Section(sid, title, (block,) if block else (reading, table), level=3))
    return out


register_section(ReportSection("loops", "Loop margins", 45, body=_body, findings=_findings))
