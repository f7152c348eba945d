"""Figures of the study (``piezostage reproduce``): tracking and error per experiment, control voltage
and adaptive gain, measured vs model hysteresis loops, the transient test and the comparison chart.

Every function writes one figure (SVG, see :func:`~piezostage.reports.figures.save_figure`)
atomically and returns its path. Colours per controller come from
:data:`~piezostage.reports.figures.CONTROLLER_COLORS`, so a controller looks the same everywhere.
Dense lines are thinned to their per-pixel extremes before drawing (:func:`~.figures.envelope`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..controllers import registry as _registry
from ..controllers.registry import FamilyView
from .figures import CONTROLLER_COLORS, _plt, envelope, figure_path, save_figure, thin

__all__ = ["experiment_figures", "tracking_figure", "control_figure", "identification_figure",
           "comparison_figure", "transient_figure", "LABELS"]

#: legend names of the controllers, in canonical order (a live view of the registered families' labels)
LABELS = FamilyView("label")


def _drawing_order() -> list:
    """drawing order: the emphasised (proposed) controller last, on top"""
    fams = _registry.families()
    return [f.name for f in fams if not f.emphasis] + [f.name for f in fams if f.emphasis]


def _style():
    return _plt()  # the house style (figures.STYLE_RC) comes with it


def _time_axis(duration: float):
    """(scale, unit) for a time axis"""
    return (1.0, "s") if duration >= 1.0 else (1e3, "ms")


def _ordered(names):
    order = _drawing_order()
    return [c for c in order if c in names] + [c for c in names if c not in order]


def _legend_order(ax):
    h, lab = ax.get_legend_handles_labels()
    order = {v: i for i, v in enumerate(list(LABELS.values()) + ["reference", "object surface"])}
    pairs = sorted(zip(h, lab), key=lambda p: order.get(p[1], 99))
    return [p[0] for p in pairs], [p[1] for p in pairs]


def tracking_figure(exp, runs: dict, path) -> Path:
    """reference and displacement (top) and tracking error e = x - x_d over the evaluation window
    (bottom) of every controller; one column per axis"""
    plt = _style()
    axes_names = exp.axes
    ncol = len(axes_names)
    fig, axs = plt.subplots(2, ncol, figsize=(6.8 if ncol == 1 else 4.2 * ncol, 5.8), squeeze=False,
                            gridspec_kw={"height_ratios": [1.0, 1.2]})
    scale, unit = _time_axis(exp.duration)
    for col, a in enumerate(axes_names):
        top, bot = axs[0, col], axs[1, col]
        first = next(iter(runs.values()))
        j = first.axis_index(a)
        t = first.t
        ((tr, rr),) = envelope(t, first.r[:, j])
        top.plot(tr * scale, rr * 1e6, color=CONTROLLER_COLORS["reference"], lw=1.6, ls="--",
                 label="reference", zorder=5)
        w = t >= exp.t_window - 1e-12
        for name in _ordered(list(runs)):
            res = runs[name]
            jj = res.axis_index(a)
            col_ = CONTROLLER_COLORS.get(name, None)
            ((tx, xx),) = envelope(res.t, res.x[:, jj])
            top.plot(tx * scale, xx * 1e6, color=col_, lw=0.9, label=LABELS.get(name, name),
                     zorder=6 if name == "aismc" else 3)
            ((te, e),) = envelope(res.t[w], (res.x[w, jj] - res.r[w, jj]) * 1e9)
            bot.plot(te * scale, e, color=col_, lw=0.8, label=LABELS.get(name, name),
                     zorder=6 if name == "aismc" else 3)
        top.axvspan(exp.t_window * scale, exp.duration * scale, color="#f2f2f2", zorder=0, label=None)
        contact = _contact_surface(exp)
        if contact is not None:
            top.axhline(contact * 1e6, color="#8c564b", lw=1.0, ls="-.", label="object surface", zorder=4)
        top.set_ylabel("displacement x [µm]")
        top.set_xlabel(f"time [{unit}]")
        bot.set_xlabel(f"time [{unit}]")
        bot.set_ylabel("tracking error x − x_d [nm]")
        bot.axhline(0.0, color="k", lw=0.5)
        if ncol > 1:
            top.set_title(f"axis {a}", loc="right")
        for ax in (top, bot):
            ax.grid(True, alpha=0.3)
    h, lab = _legend_order(axs[0, 0])
    rect = _top_legend(fig, h, lab, f"{exp.name}: tracking (shaded: evaluation window) and error over the window")
    return save_figure(fig, path, tight=rect)


def _contact_surface(exp):
    """the position [m] of the object an experiment's realism puts in contact, or None"""
    real = getattr(exp, "realism", None) or {}
    if not real.get("contact_stiffness"):
        return None
    from ..models.twin import Realism

    return real.get("contact_position", Realism().contact_position)


#: the height [in] a top legend (:func:`_top_legend`) takes above the panels: the title and one row
TOP_LEGEND_HEAD = 0.4


def _top_legend(fig, handles, labels, title: str) -> tuple:
    """title and one legend row above all panels; returns the rect the panels are laid out in
    (``save_figure``'s ``tight``)"""
    h = fig.get_figheight()
    fig.suptitle(title, y=1.0 - 0.02 / h)
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1.0 - 0.2 / h), ncol=len(labels),
               frameon=False, handlelength=1.6, columnspacing=1.2)
    return (0.0, 0.0, 1.0, 1.0 - TOP_LEGEND_HEAD / h)


def control_figure(exp, runs: dict, path) -> Path:
    """control voltage u of every controller (top) and the AISMC adaptive gain K_hat (bottom)"""
    plt = _style()
    has_gain = any("K_hat" in r.monitors for r in runs.values())
    a = exp.axes[0]
    fig, axs = plt.subplots(2 if has_gain else 1, 1, figsize=(6.4, 5.4 if has_gain else 3.4), squeeze=False)
    scale, unit = _time_axis(exp.duration)
    ax = axs[0, 0]
    for name in _ordered(list(runs)):
        res = runs[name]
        j = res.axis_index(a)
        ((tu, uu),) = envelope(res.t, res.u[:, j])
        ax.plot(tu * scale, uu, color=CONTROLLER_COLORS.get(name), lw=0.8, label=LABELS.get(name, name),
                zorder=6 if name == "aismc" else 3)
    ax.set_xlabel(f"time [{unit}]")
    ax.set_ylabel("DAC voltage u [V]")
    ax.grid(True, alpha=0.3)
    h, lab = _legend_order(ax)
    if has_gain:
        ax = axs[1, 0]
        for name in _ordered(list(runs)):
            res = runs[name]
            if "K_hat" not in res.monitors:
                continue
            for a2 in exp.axes:
                j = res.axis_index(a2)
                ((tk, kk),) = envelope(res.t, res.monitors["K_hat"][:, j])
                ax.plot(tk * scale, kk, color=CONTROLLER_COLORS.get(name),
                        lw=1.0, ls="-" if a2 == a else ":",
                        label=f"{LABELS.get(name, name)}, axis {a2}" if len(exp.axes) > 1 else LABELS.get(name, name))
        ax.set_xlabel(f"time [{unit}]")
        ax.set_ylabel("adaptive gain K̂ [m/s²]")
        ax.grid(True, alpha=0.3)
        if len(exp.axes) > 1:
            ax.legend(loc="best", frameon=False)
    rect = _top_legend(fig, h, lab, f"{exp.name}: control voltage (axis {a}; piezo voltage = 20 u)"
                       + (" and AISMC adaptive gain" if has_gain else ""))
    return save_figure(fig, path, tight=rect)


def experiment_figures(exp, runs: dict, out: Path) -> list:
    """the figures of one experiment: tracking-NAME and control-NAME"""
    return [tracking_figure(exp, runs, figure_path(out, f"tracking-{exp.name}")),
            control_figure(exp, runs, figure_path(out, f"control-{exp.name}"))]


def identification_figure(t, u, y, y_model, path, *, title: str = "") -> Path:
    """the paper's Figs. 2-3: measured vs model hysteresis loop (left), displacement over time
    (top right) and the model error (bottom right)"""
    plt = _style()
    t, u, y, ym = (np.asarray(v, dtype=float) for v in (t, u, y, y_model))
    fig = plt.figure(figsize=(10.0, 4.4))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.0, 1.15], height_ratios=[1.4, 1.0])
    ax1 = fig.add_subplot(gs[:, 0])
    ax2 = fig.add_subplot(gs[0, 1])
    ax3 = fig.add_subplot(gs[1, 1], sharex=ax2)
    ul, yl, yml = thin(u, y, ym)
    ax1.plot(ul, yl * 1e6, color=CONTROLLER_COLORS["measured"], lw=1.6, alpha=0.7, label="measured y")
    ax1.plot(ul, yml * 1e6, color=CONTROLLER_COLORS["model"], lw=0.9, ls="--", label="identified model (free run)")
    ax1.set_xlabel("DAC voltage u [V]  (piezo voltage = 20 u)")
    ax1.set_ylabel("displacement [µm]")
    ax1.set_title("hysteresis loop")
    ax1.grid(True, alpha=0.3)
    ax1.legend(loc="upper left", frameon=False)
    scale, unit = _time_axis(t[-1] if t.size else 0.0)
    (ty, yy), (tm, ymm) = envelope(t, y, ym)
    ax2.plot(ty * scale, yy * 1e6, color=CONTROLLER_COLORS["measured"], lw=1.6, alpha=0.7, label="measured y")
    ax2.plot(tm * scale, ymm * 1e6, color=CONTROLLER_COLORS["model"], lw=0.9, ls="--", label="identified model")
    ax2.set_ylabel("displacement [µm]")
    ax2.set_title("time series")
    ax2.grid(True, alpha=0.3)
    ax2.tick_params(labelbottom=False)
    err = (ym - y) * 1e9
    ((tq, eq),) = envelope(t, err)
    ax3.plot(tq * scale, eq, color="#ff7f0e", lw=0.4, alpha=0.8)
    rms = float(np.sqrt(np.mean(err**2))) if err.size else 0.0
    ax3.set_ylabel("model − measured [nm]")
    ax3.set_xlabel(f"time [{unit}]")
    ax3.grid(True, alpha=0.3)
    ax3.text(0.99, 0.95, f"RMS {rms:.3g} nm (sensor noise included)", transform=ax3.transAxes, ha="right", va="top",
             fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, tight=True)


def comparison_figure(records: list, path, *, metric: str = "e_rms_permille", peak: str = "e_max_permille") -> Path:
    """RMS error (bars) and maximum error (a tick at the end of each bar) of every controller per
    experiment and axis, log scale; a failed run is marked with a cross at the left.

    Horizontal bars, one row per experiment and axis from top to bottom in record order (the order
    of the report's headline table, which it stands beside): the figure grows in height with the
    number of runs, so it stays legible beside the table however many experiments the study has."""
    plt = _style()
    groups, ctrls = [], []
    for r in records:
        g = (r["experiment"], r["axis"])
        if g not in groups:
            groups.append(g)
        if r["controller"] not in ctrls:
            ctrls.append(r["controller"])
    ctrls = [c for c in LABELS if c in ctrls] + [c for c in ctrls if c not in LABELS]
    multi_axis = len({g[1] for g in groups}) > 1
    labels = [f"{e} ({a})" if multi_axis and sum(1 for g in groups if g[0] == e) > 1 else e for e, a in groups]
    rec = {(r["experiment"], r["axis"], r["controller"]): r for r in records}
    fig, ax = plt.subplots(figsize=(4.6, 1.5 + (0.06 + 0.06 * len(ctrls)) * len(groups)))
    width = 0.8 / max(1, len(ctrls))
    y = np.arange(len(groups))
    for k, c in enumerate(ctrls):
        ys = y + (k - (len(ctrls) - 1) / 2) * width
        vals = [rec.get((e, a, c)) for e, a in groups]
        ok = [r is not None and r.get("status") == "ok" and r.get(metric) is not None for r in vals]
        rms = np.array([r[metric] if o else np.nan for r, o in zip(vals, ok)], dtype=float)
        mx = np.array([r.get(peak) if o and r.get(peak) is not None else np.nan for r, o in zip(vals, ok)], dtype=float)
        color = CONTROLLER_COLORS.get(c)
        ax.barh(ys[np.isfinite(rms)], rms[np.isfinite(rms)], width * 0.92, color=color, label=LABELS.get(c, c))
        ax.plot(mx[np.isfinite(mx)], ys[np.isfinite(mx)], ls="none", marker="|", ms=max(3.0, 40 * width), mew=1.6,
                color=color)
        for i in (i for i, r in enumerate(vals) if r is not None and not ok[i]):
            ax.annotate("×", (0.0, ys[i]), xycoords=("axes fraction", "data"), ha="left", va="center",
                        color=color, fontsize=10)
    ax.plot([], [], ls="none", marker="|", ms=8, mew=1.6, color="#444444", label="max (tick)")
    ax.set_xscale("log")
    ax.set_xlabel("tracking error [‰ of the reference range]")
    ax.set_yticks(y)
    ax.set_yticklabels(labels)
    ax.set_ylim(len(groups) - 0.4, -0.6)  # the first run on top, as in the table
    ax.grid(True, axis="x", which="major", alpha=0.35)
    ax.grid(True, axis="x", which="minor", alpha=0.12)
    h, lab = ax.get_legend_handles_labels()  # the controllers, then the tick's key
    order = sorted(range(len(lab)), key=lambda i: lab[i] == "max (tick)")
    ax.legend([h[i] for i in order], [lab[i] for i in order], loc="lower left", bbox_to_anchor=(-0.02, 1.0), ncol=2,
              frameon=False, handlelength=1.4, columnspacing=1.0)
    return save_figure(fig, path, tight=True)


def transient_figure(traces: dict, path, *, band_nm: float = 100.0, T_f: float | None = 2e-3) -> Path:
    """|e| over the first milliseconds of the transient test (log scale): AISMC in both nominal
    modes, the baselines of the first transient experiment for comparison"""
    plt = _style()
    fig, ax = plt.subplots(figsize=(8.4, 4.0))
    styles = ["-", "--", "-.", ":"]
    for i, (exp_name, runs) in enumerate(traces.items()):
        for name in _ordered(list(runs)):
            if name != "aismc" and i > 0:
                continue  # the baselines do not depend on the AISMC mode
            tr = runs[name]
            e = np.maximum(np.abs(tr["e"]) * 1e9, 1e-1)
            lab = f"AISMC, {exp_name}" if name == "aismc" else LABELS.get(name, name)
            ax.plot(tr["t"] * 1e3, e, color=CONTROLLER_COLORS.get(name), lw=1.2 if name == "aismc" else 0.8,
                    ls=styles[i % len(styles)] if name == "aismc" else "-", alpha=1.0 if name == "aismc" else 0.6,
                    label=lab, zorder=6 if name == "aismc" else 3)
    ax.axhline(band_nm, color="k", lw=0.6, ls=":", label=f"settling band {band_nm:g} nm")
    if T_f:
        ax.axvline(T_f * 1e3, color="#555555", lw=0.6, ls="--", label=f"T_f = {T_f * 1e3:g} ms")
    ax.set_yscale("log")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("|x − x_d| [nm]")
    ax.set_title("finite-time transient test: stage at rest at 0, x_d(0) = 20 µm")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return save_figure(fig, path, tight=True)
