"""Figures people in the field expect. Every function writes a PNG atomically and returns its path."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..io import atomic_write_bytes

#: one colour per controller, used in every figure and report
CONTROLLER_COLORS = {"aismc": "#d62728", "pid": "#1f77b4", "smc": "#2ca02c", "smc-pi": "#9467bd",
                     "reference": "#000000", "measured": "#7f7f7f", "model": "#d62728"}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path) -> Path:
    """render ``fig`` to PNG in memory, then write it atomically"""
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def hysteresis_figure(u, x, path, *, title: str = "", y_measured=None, model=None, model_label: str = "model") -> Path:
    """displacement [um] against DAC voltage [V]: the hysteresis loop (optionally measured + model)"""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.0, 4.6))
    u = np.asarray(u)
    if y_measured is not None:
        ax.plot(u, np.asarray(y_measured) * 1e6, color=CONTROLLER_COLORS["measured"], lw=0.6, alpha=0.6, label="measured y")
    ax.plot(u, np.asarray(x) * 1e6, color="#1f77b4", lw=1.2, label="true displacement x" if model is None else "measured")
    if model is not None:
        ax.plot(u, np.asarray(model) * 1e6, color=CONTROLLER_COLORS["model"], lw=1.0, ls="--", label=model_label)
    ax.set_xlabel("DAC voltage u [V]  (piezo voltage = 20 u)")
    ax.set_ylabel("displacement [µm]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", frameon=False)
    if title:
        ax.set_title(title)
    return save_figure(fig, path)
