"""Figures of the learning feedforward (issue 12): the error per trial, log scale."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import _plt, save_figure

__all__ = ["learning_figure"]


def learning_figure(series, path, *, title: str = "", ylabel: str = "RMS tracking error [‰ of the range]") -> Path:
    """the error per trial (trial 0: without learning), log scale, one line per ``series`` item
    ``(label, trials, values, style, color or None)``; lines with a missing value are left out.
    Written atomically (SVG, or PNG for a ``.png`` path)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    drawn = 0
    for label, trials, values, style, color in series:
        v = np.array([np.nan if x is None else x for x in values], dtype=float)
        if v.size and np.all(np.isfinite(v)) and np.all(v > 0):
            ax.semilogy(np.asarray(trials), v, style, label=label, color=color, ms=3.5, lw=1.1)
            drawn += 1
    ax.set_xlabel("trial (0 = without learning)")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if drawn:
        ax.legend(frameon=False, fontsize=8)
    return save_figure(fig, path, tight=True)
