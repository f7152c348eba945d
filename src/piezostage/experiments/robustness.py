"""The study's robustness phase (issue 10): every controller kind on the same uncertain plants.

For each controller kind, the design the study made for the multi-frequency experiment (from the
identified model) runs on the same ``draws`` true plants drawn around the plant's nominal model
(:func:`~piezostage.tuning.uncertainty_study`: the plant and sensor noise of draw b depend on
(seed, b) only, so every controller meets the same plants), with the plant's realism (its fixed mismatch
replaced by the uncertainty). Per controller, ``metrics.json["robustness"]`` holds every draw's RMS
error (the distribution the report draws), its median, 95 % quantile and worst case, the failed
draws, the supervisor's trips and the draws above :data:`LIMIT_PERMILLE`. The AISMC design's guaranteed region is taken from
the design (``gains.guaranteed_region``) when the design states one.

The payload and contact experiments are ordinary suite experiments (``payload-*``,
``grip-release`` in ``suite.toml``): every controller runs them like any other experiment.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["robustness_phase", "ROBUST_DRAWS", "QUICK_DRAWS", "LIMIT_PERMILLE",
           "guaranteed_region"]

#: draws of the full study and of ``reproduce --quick``
ROBUST_DRAWS = 256
QUICK_DRAWS = 64
#: the run per draw: the multi-frequency reference for 0.4 s, the error over the last half
DURATION = 0.4
#: the issue's accuracy limit for the worst draw [per mille]
LIMIT_PERMILLE = 2.5


def _finite(v):
    return float(v) if v is not None and math.isfinite(float(v)) else None


def guaranteed_region(gains, model=None) -> dict | None:
    """the region a design guarantees, as measured: ``gains.guaranteed_region`` (a dict, or an object
    with ``to_dict()``) when the gains carry one; else, for an AISMC design and its design ``model``,
    :func:`piezostage.tuning.robustness_report` (what ``piezostage design`` prints: median / worst
    over the default set on the design stage, the stiffness and mass deviations survived alone);
    None otherwise"""
    region = getattr(gains, "guaranteed_region", None)
    if region is None and model is not None and type(gains).__name__ == "AISMCGains":
        from ..tuning.aismc import robustness_report

        return {name: f"{value} {unit}".strip() for name, value, unit in robustness_report(gains, model).rows()}
    if region is None:
        return None
    if hasattr(region, "to_dict"):
        region = region.to_dict()
    return dict(region) if isinstance(region, dict) else {"value": str(region)}


def robustness_phase(designs: dict, plant, *, uncertainty: str | None = None, draws: int = ROBUST_DRAWS,
                     seed: int = 0, design_model=None, progress=None) -> dict:
    """``designs`` maps a controller kind to its gains (None: design failed); ``plant`` is the
    study's Stage; ``uncertainty`` the set in the text of :meth:`~piezostage.scale.Uncertainty.parse`
    (None: ``tuning.DEFAULT_UNCERTAINTY``, the issue's uniform +-30 % in m, k, beta0, sigma1, psi3
    and +-10 % in T); ``design_model`` the model the designs came from (for the AISMC's guaranteed
    region). Returns the JSON-ready ``metrics.json["robustness"]`` entry."""
    from ..controllers.serialization import controller_from_gains
    from ..signals import multi_reference
    from ..tuning.robustness import DEFAULT_UNCERTAINTY, uncertainty_study

    uncertainty = DEFAULT_UNCERTAINTY if uncertainty is None else uncertainty

    out = {"uncertainty": uncertainty, "draws": int(draws), "seed": int(seed), "reference": "multi",
           "duration_s": DURATION, "window_s": DURATION / 2, "limit_permille": LIMIT_PERMILLE, "controllers": {}}
    for kind, gains in designs.items():
        entry = {}
        out["controllers"][kind] = entry
        if gains is None:
            entry["error"] = "design failed"
            continue
        try:
            st = uncertainty_study(controller_from_gains(gains), plant, uncertainty, reference=multi_reference(),
                                   duration=DURATION, draws=draws, seed=seed)
        except Exception as exc:  # noqa: BLE001 - one controller's study must not stop the others
            entry["error"] = f"{type(exc).__name__}: {exc}"
            continue
        rms = st.e_rms_permille
        ok = np.isfinite(rms)
        vals = rms[ok]
        entry.update(e_rms_permille=[float(v) if o else None for v, o in zip(rms, ok)],
                     failed=int((~ok).sum()), tripped=st.n_tripped, above_limit=st.above(LIMIT_PERMILLE),
                     median=_finite(np.median(vals)) if vals.size else None,
                     q95=_finite(np.quantile(vals, 0.95)) if vals.size else None,
                     worst=_finite(vals.max()) if vals.size else None,
                     worst_draw=int(np.argmax(np.where(ok, rms, -1.0))) if vals.size else None)
        try:
            region = guaranteed_region(gains, design_model)
        except Exception as exc:  # noqa: BLE001 - the measurement of the region must not stop the study
            region = {"error": f"{type(exc).__name__}: {exc}"}
        if region is not None:
            entry["guaranteed_region"] = region
        if progress is not None:
            progress.note(f"robustness of {kind}: median {entry['median']} per mille over {draws} draws")
    return out
