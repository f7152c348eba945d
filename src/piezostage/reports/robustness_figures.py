"""Figures of the study's robustness results (issue 10): the distribution of the RMS error over the
uncertain plants per controller (empirical CDF) and the payload sweep (RMS error against the moving
mass). Each function writes one figure atomically and returns its path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .experiment_figures import LABELS, _ordered, _style
from .figures import CONTROLLER_COLORS, save_figure

__all__ = ["robustness_cdf_figure", "payload_sweep_figure", "payload_points"]


def robustness_cdf_figure(robustness: dict, path) -> Path:
    """empirical CDF of the per-draw RMS error of every controller (log x); a draw that failed counts
    as beyond the axis, so a curve that stops below 1 shows the share of failed draws"""
    plt = _style()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ctrls = robustness.get("controllers") or {}
    n = int(robustness.get("draws") or 0)
    for name in _ordered(list(ctrls)):
        vals = np.array([v for v in ctrls[name].get("e_rms_permille") or [] if v is not None], dtype=float)
        if vals.size == 0 or n == 0:
            continue
        xs = np.sort(vals)
        ys = np.arange(1, xs.size + 1) / n
        ax.step(np.concatenate([[xs[0]], xs]), np.concatenate([[0.0], ys]), where="post",
                color=CONTROLLER_COLORS.get(name), lw=1.6 if name == "aismc" else 1.1, label=LABELS.get(name, name),
                zorder=6 if name == "aismc" else 3)
    limit = robustness.get("limit_permille")
    if limit:
        ax.axvline(limit, color="#444444", lw=0.8, ls=":", label=f"{limit:g} ‰")
    ax.set_xscale("log")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("RMS tracking error over the window [‰ of the reference range]")
    ax.set_ylabel("share of the draws")
    ax.grid(True, which="major", alpha=0.35)
    ax.grid(True, which="minor", alpha=0.1)
    ax.legend(loc="lower right", frameon=False)
    ax.set_title(f"{n} plants drawn from {robustness.get('uncertainty', '')}".replace(":uniform", ""), fontsize=8)
    return save_figure(fig, path, tight=True)


def payload_points(records: list) -> dict:
    """controller -> sorted [(mass factor, e_rms [per mille] or None, e_max)] of the ``payload-*``
    experiments (a record without ``mass_factor`` carries no payload: factor 1)"""
    out: dict = {}
    for r in records:
        if not str(r.get("experiment", "")).startswith("payload-") or r.get("axis") != "x":
            continue
        ok = r.get("status") == "ok" and r.get("e_rms_permille") is not None
        out.setdefault(r["controller"], []).append(
            (float(r.get("mass_factor") or 1.0), r["e_rms_permille"] if ok else None,
             r.get("e_max_permille") if ok else None))
    return {c: sorted(v) for c, v in out.items()}


def payload_sweep_figure(records: list, path) -> Path:
    """RMS error (line) and maximum error (faint) against the moving mass relative to the stage's
    own, per controller, log y; a failed run is a cross at the bottom"""
    plt = _style()
    pts = payload_points(records)
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for name in _ordered(list(pts)):
        f = np.array([p[0] for p in pts[name]])
        rms = np.array([np.nan if p[1] is None else p[1] for p in pts[name]])
        mx = np.array([np.nan if p[2] is None else p[2] for p in pts[name]])
        col = CONTROLLER_COLORS.get(name)
        ax.plot(f, rms, marker="o", ms=4, color=col, lw=1.6 if name == "aismc" else 1.1, label=LABELS.get(name, name),
                zorder=6 if name == "aismc" else 3)
        ax.plot(f, mx, ls=":", color=col, lw=0.9, alpha=0.7)
        for fx in f[~np.isfinite(rms)]:
            ax.annotate("×", (fx, 0.0), xycoords=("data", "axes fraction"), ha="center", va="bottom", color=col)
    ax.plot([], [], ls=":", color="#444444", label="max")
    ax.set_yscale("log")
    ax.set_xlabel("moving mass / the stage's own (payload mounted after the design)")
    ax.set_ylabel("tracking error [‰]")
    ax.grid(True, which="major", alpha=0.35)
    ax.legend(loc="upper left", frameon=False, ncol=3)
    return save_figure(fig, path, tight=True)
