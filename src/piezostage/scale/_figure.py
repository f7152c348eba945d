"""The Monte Carlo figure: error histograms and the error against the most influential parameter."""

from __future__ import annotations

import numpy as np

from ..models.params import PARAM_UNITS
from ..reports.figures import CONTROLLER_COLORS, _plt, save_figure

__all__ = ["monte_carlo_figure", "most_influential"]


def most_influential(result, metric: str = "e_max_permille"):
    """(field, Spearman rank correlation) of the uncertain parameter most correlated with ``metric``
    over the draws that ran to the end, or (None, nan) when there is none to rank"""
    from scipy.stats import spearmanr

    ok = result.ok
    best, rho_best = None, float("nan")
    if ok.sum() < 3:
        return best, rho_best
    y = result.metrics[metric][ok]
    for f in result.uncertain_fields:
        x = result.params[f][ok]
        if np.ptp(x) == 0 or np.ptp(y) == 0:
            continue
        rho = float(spearmanr(x, y).statistic)
        if np.isfinite(rho) and (best is None or abs(rho) > abs(rho_best)):
            best, rho_best = f, rho
    return best, rho_best


def monte_carlo_figure(result, path, *, title: str = "", kind: str = "aismc"):
    """left: histograms of e_rms and e_max [per mille] over the draws that ran to the end; right:
    e_max against the most influential uncertain parameter (failed draws marked at the top)"""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 4.2))
    ok = result.ok
    color = CONTROLLER_COLORS.get(kind, "#1f77b4")
    for name, alpha, lab in (("e_rms_permille", 0.85, "e_rms"), ("e_max_permille", 0.45, "e_max")):
        v = result.metrics[name][ok]
        if v.size:
            a1.hist(v, bins=max(5, min(40, int(np.sqrt(v.size)) + 1)), color=color, alpha=alpha, label=lab)
    a1.set_xlabel("tracking error [per mille of the reference range]")
    a1.set_ylabel("draws")
    a1.legend(frameon=False)
    a1.grid(True, alpha=0.3)
    f, rho = most_influential(result)
    if f is not None:
        x = result.params[f]
        a2.scatter(x[ok], result.metrics["e_max_permille"][ok], s=12, color=color, label="ran to the end")
        if (~ok).any():
            top = float(np.nanmax(result.metrics["e_max_permille"])) if ok.any() else 1.0
            a2.scatter(x[~ok], np.full(int((~ok).sum()), top * 1.1), marker="x", color="k", label="failed")
        a2.set_xlabel(f"{f} of the true plant [{PARAM_UNITS[f]}]  (Spearman rho = {rho:.2f})")
        a2.legend(frameon=False)
    else:
        a2.text(0.5, 0.5, "no uncertain parameter to rank", ha="center", va="center", transform=a2.transAxes)
    a2.set_ylabel("e_max [per mille]")
    a2.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)
