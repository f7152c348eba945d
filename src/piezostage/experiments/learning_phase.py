"""The study's learning phase (issue 12): a learned feedforward on top of every controller.

For each controller kind's design (the one of the multi-frequency experiment on x, designed from
the identified model), trials of model-inverse ILC on the reference (:func:`piezostage.learning.learn`)
on the study's plant: the learning filter from the loop linearised on the *design model* (not on the
plant the trials run on), the plant's datasheet sensor bandwidth shaping the reading's target.
References: the suite's multi-frequency reference and the fast axis of a 50 Hz, 30 um raster scan
(image region: the central 80 % of each line). Each trial lets the loop settle from rest over
whole periods covering at least ``SETTLE_S``, then learns from 1 period under ``reproduce --quick``
(3 trials) and 2 in the full study (10 trials). Results go to ``metrics.json`` under ``"learning"``; the
report's "Learning feedforward" section (:mod:`piezostage.reports.learning_sections`) shows them.
"""

from __future__ import annotations

import dataclasses
import math

from ..errors import ParameterError

__all__ = ["learning_phase", "TRIALS", "QUICK_TRIALS", "RASTER_LINE_RATE"]

#: learning trials in the full study and under --quick
TRIALS, QUICK_TRIALS = 10, 3
#: the raster scan's line rate [Hz] and range [m] (issue 12's must-show scan)
RASTER_LINE_RATE, RASTER_RANGE = 50.0, 30e-6
#: time [s] the loop settles from rest in each trial before the periods the learning reads
SETTLE_S = 0.2
#: the per-trial columns kept in metrics.json
_COLUMNS = ("e_rms_permille", "e_rms_nm", "e_measured_rms_permille", "image_e_rms_permille", "image_e_rms_nm",
            "image_line_dev_rms_nm", "image_trace_retrace_rms_nm")


def _finite(v):
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def learning_references(multi) -> list:
    """[(name, periodic Signal, raster or None, options overrides, description)]"""
    from ..signals.raster import raster_reference

    ras = raster_reference(RASTER_LINE_RATE, range=RASTER_RANGE)
    refs = []
    if multi is not None:
        refs.append(("multi", multi, None, {"q_cutoff": 600.0},
                     "the study's multi-frequency reference (axis x)"))
    refs.append((ras.name, ras.fast, ras, {"q_cutoff": 1500.0, "gain_min": None},
                 f"the fast axis of a raster scan, {RASTER_LINE_RATE:g} Hz lines over {RASTER_RANGE * 1e6:g} µm "
                 f"(triangle with smooth turnarounds), errors over the image region (central "
                 f"{ras.image * 100:g} % of each line)"))
    return refs


def learning_phase(designs: dict, model, plant, folder, *, multi, fs: float, quick: bool, figures: bool,
                   seed: int, substeps: int | None = None, progress=None) -> tuple:
    """(the ``metrics.json["learning"]`` document, figure files). ``designs``: controller kind ->
    (design label, gains or None); ``model``: the design model; ``plant``: the Stage of the trials;
    ``multi``: the multi-frequency reference Signal (None: the raster only)."""
    from ..controllers.serialization import controller_from_gains
    from ..learning import ILCOptions, TwinTrials, closed_loop_response, learn, reference_period

    trials = QUICK_TRIALS if quick else TRIALS
    periods = 2 if quick else 3
    bandwidth = float(plant.realism.sensor_bandwidth)
    doc = {"trials": trials, "learned_from_periods": periods - 1, "settle_s": SETTLE_S,
           "sensor_bandwidth_hz": bandwidth, "method": "inverse", "references": [], "runs": []}
    files = []
    for r_i, (name, ref, raster, over, description) in enumerate(learning_references(multi)):
        one = reference_period(ref, fs)
        # the loop settles from rest for at least SETTLE_S before the periods the learning reads: a
        # transient that outlives the settle periods is not repetitive, and no learning removes it
        # (with one 20 ms period of the raster it left 16-25 nm of line-to-line deviation)
        settle = max(1, math.ceil(SETTLE_S * fs / one.size - 1e-9))
        base = dict(method="inverse", gain=1.0, gain_min=0.1, q_cutoff=600.0, sensor_bandwidth=bandwidth,
                    periods=settle + periods - 1, settle=settle)
        base.update(over)
        opts = ILCOptions(**base)
        doc["references"].append({"name": name, "description": description, "period_s": one.size / fs,
                                  "range_um": float(one.max() - one.min()) * 1e6, "image": raster is not None,
                                  "periods": opts.periods, "settle_periods": opts.settle,
                                  "options": opts.to_dict()})
        metrics = None
        if raster is not None:
            def metrics(t, r, x, _ras=raster):
                return _ras.metrics(t, x, r=r)
        for c_i, (kind, (label, gains)) in enumerate(designs.items()):
            run = {"reference": name, "controller": kind, "design": label}
            if gains is None:
                run["error"] = "design failed"
                doc["runs"].append(run)
                continue
            try:
                ctrl = controller_from_gains(gains)
                run_opts, T = opts, None
                try:
                    T = closed_loop_response(ctrl, model, y0=float(one.mean()))
                    run["method"] = "inverse"
                except ParameterError as exc:   # e.g. a loop saturated at the operating point on the model
                    run_opts = dataclasses.replace(opts, method="phase-lead", gain=0.5, gain_min=None)
                    run["method"] = "phase-lead"
                    run["method_note"] = f"the loop does not linearise on the design model ({exc})"
                res = learn(TwinTrials(plant, ctrl, seed=seed + 1000 * r_i + 100 * c_i, substeps=substeps), ref,
                            trials=trials, options=run_opts, response=T, metrics=metrics, name=name)
            except Exception as exc:  # noqa: BLE001 - one controller's learning must not stop the study
                run["error"] = f"{type(exc).__name__}: {exc}"
                doc["runs"].append(run)
                continue
            run["rho"] = _finite(res.rho)
            for key in _COLUMNS:
                col = [_finite(row.get(key)) for row in res.table]
                if any(v is not None for v in col):
                    run[key] = col
            key = "image_e_rms_permille" if raster is not None else "e_rms_permille"
            e = run[key]
            run.update(metric=key, before=e[0], after=e[-1], best=min(v for v in e if v is not None))
            run["ratio"] = e[0] / e[-1] if e[0] and e[-1] else None
            doc["runs"].append(run)
            if progress is not None:
                progress.note(f"learning: {kind} on {name}")
        if figures:
            from ..reports.figures import CONTROLLER_COLORS, FIGURE_SUFFIX
            from ..reports.experiment_figures import LABELS
            from ..reports.learning_figures import learning_figure

            runs = [r for r in doc["runs"] if r["reference"] == name and "metric" in r]
            if runs:
                key = runs[0]["metric"]
                where = "image region, true displacement" if raster is not None else "true displacement"
                path = folder / f"learning-{name}{FIGURE_SUFFIX}"
                files.append(learning_figure(
                    [(LABELS.get(r["controller"], r["controller"]), list(range(len(r[key]))), r[key], "o-",
                      CONTROLLER_COLORS.get(r["controller"])) for r in runs], path,
                    title=f"learning on {name}: RMS error per trial ({where})"))
                doc["references"][-1]["figure"] = path.name
    return doc, files
