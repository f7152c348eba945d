"""The study's loop phase: every designed controller's loop on the plant, in the frequency domain.

For the first design of each controller kind (designed from the identified model), on the study's
plant (the twin, its simulated plant with the mismatch): the linearised sampled loop
(:func:`~piezostage.analysis.loop_analysis`) and, unless ``reproduce --quick``, the loop measured on
the plant by a multisine injected at its input (:func:`~piezostage.deploy.measure_loop`), both
about the middle of the study's reference band. Results go to ``metrics.json`` under ``"loops"``,
the Bode (L, S, T) and Nyquist figures beside the others; the report's "Loop margins" section
(:mod:`piezostage.reports.loop_sections`) shows them.
"""

from __future__ import annotations

import math

__all__ = ["loop_phase", "LOOP_Y0"]

#: operating position of the loop analysis [m]: the middle of METHOD §6.1's references (10-30 um)
LOOP_Y0 = 20e-6


def _finite(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


def _margins(m) -> dict:
    d = m.as_dict()
    return {k: _finite(d[k]) if not isinstance(d[k], list) else d[k]
            for k in ("gain_margin_db", "phase_crossover_hz", "phase_margin_deg", "gain_crossover_hz",
                      "modulus_margin", "peak_sensitivity", "peak_sensitivity_hz", "bandwidth_hz",
                      "sensitivity_bandwidth_hz")}


def loop_phase(designs: dict, plant, folder, *, measure: bool, figures: bool, seed: int, progress=None) -> tuple:
    """(loops, figure files): ``designs`` maps a design label to (controller kind, gains or None)"""
    from ..analysis import loop_analysis
    from ..deploy.measure import measure_loop
    from ..controllers.serialization import controller_from_gains

    loops = []
    files = []
    seen = set()
    for i, (label, (kind, gains)) in enumerate(designs.items()):
        # one loop per controller kind: the first design of it (variants of a kind, e.g. the AISMC's
        # fixed-time mode, which runs the LQR gains after T_f, or B3 over other spans, barely differ)
        if gains is None or kind in seen:
            continue
        seen.add(kind)
        ctrl = controller_from_gains(gains)
        entry = {"design": label, "controller": kind, "y0_um": LOOP_Y0 * 1e6}
        try:
            la = loop_analysis(ctrl, plant, true=True, y0=LOOP_Y0, n_points=600)
        except Exception as exc:  # noqa: BLE001 - one controller's analysis must not stop the study
            entry["error"] = f"{type(exc).__name__}: {exc}"
            loops.append(entry)
            continue
        entry.update(linearised=_margins(la.margins), stable=la.stable, max_pole=la.max_pole,
                     exact=la.controller.exact, linearisation=la.controller.note)
        me = None
        if measure:
            try:
                me = measure_loop(ctrl, plant, y0=LOOP_Y0, amplitude=5e-3, period=0.2, n_periods=4, seed=seed + i)
                entry["measured"] = _margins(me.margins)
                entry["measurement"] = {"amplitude_mV": 5.0, "lines": int(me.f.size), "periods": 4, "period_s": 0.2}
            except Exception as exc:  # noqa: BLE001
                entry["measured_error"] = f"{type(exc).__name__}: {exc}"
        if figures:
            from ..reports.figures import FIGURE_SUFFIX
            from ..reports.frequency_figures import loop_figures

            stem = "loop-" + "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in label).strip("-")
            figs = loop_figures(la, folder, measurement=me, name=stem, suffix=FIGURE_SUFFIX)
            entry["figures"] = {k: p.name for k, p in figs.items()}
            files += list(figs.values())
        loops.append(entry)
        if progress is not None:
            progress.note(f"loop of {label}")
    return loops, files
