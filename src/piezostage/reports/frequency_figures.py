"""Frequency-domain figures: Bode plots of measured and model FRFs, loop Bode (L, S, T) and Nyquist.

Every function writes a PNG atomically (:func:`~piezostage.reports.figures.save_figure`) and
returns its path; matplotlib is imported on first use.
"""

from __future__ import annotations

import math

import numpy as np

from .figures import CONTROLLER_COLORS, _plt, save_figure

__all__ = ["bode_figure", "loop_bode_figure", "nyquist_figure", "loop_figures", "controller_loops"]


def _phase(H):
    return np.degrees(np.unwrap(np.angle(np.asarray(H, dtype=complex))))


def bode_figure(f, H, path, *, coherence=None, model=None, resonances=(), unit: str = "", title: str = "",
                labels=("measured", "model")):
    """Bode plot of a measured FRF ``H`` at ``f`` [Hz] (magnitude in dB of ``unit``), optionally the
    coherence, a model's response ``model`` = (f_model, H_model) and markers at the ``resonances``
    (objects with ``f_hz`` and ``zeta``)"""
    plt = _plt()
    rows = 3 if coherence is not None else 2
    fig, axes = plt.subplots(rows, 1, figsize=(7.5, 2.3 * rows + 1.0), sharex=True,
                             gridspec_kw={"height_ratios": [3, 2, 1][:rows]})
    am, ap = axes[0], axes[1]
    f = np.asarray(f, dtype=float)
    H = np.asarray(H, dtype=complex)
    good = np.ones(f.size, dtype=bool) if coherence is None else np.asarray(coherence) >= 0.5
    mag = 20 * np.log10(np.abs(H))
    am.semilogx(f, np.where(good, mag, np.nan), color=CONTROLLER_COLORS["measured"], lw=1.0, label=labels[0])
    if not good.all():   # incoherent lines faint, their phase not shown (unwrapping noise means nothing)
        am.semilogx(f, mag, color=CONTROLLER_COLORS["measured"], lw=0.5, alpha=0.3, label="coherence < 0.5")
    ph = np.full(f.size, np.nan)
    ph[good] = _phase(H[good])
    ap.semilogx(f, ph, color=CONTROLLER_COLORS["measured"], lw=1.0)
    if model is not None:
        fm, Hm = np.asarray(model[0], dtype=float), np.asarray(model[1], dtype=complex)
        am.semilogx(fm, 20 * np.log10(np.abs(Hm)), color=CONTROLLER_COLORS["model"], lw=1.0, ls="--", label=labels[1])
        # align the model's unwrapped phase with the measured one at the first common frequency
        pm = _phase(Hm)
        if good.any():
            pm += 360.0 * np.round((np.interp(fm[0], f[good], ph[good]) - pm[0]) / 360.0)
        ap.semilogx(fm, pm, color=CONTROLLER_COLORS["model"], lw=1.0, ls="--")
    for r in resonances:
        am.axvline(r.f_hz, color="#ff7f0e", lw=0.8, ls=":")
        am.annotate(f"{r.f_hz:.4g} Hz\nζ = {r.zeta:.3g}", xy=(r.f_hz, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(3, -3), textcoords="offset points", va="top", fontsize=7, color="#ff7f0e")
    am.set_ylabel(f"|H| [dB {unit}]" if unit else "|H| [dB]")
    ap.set_ylabel("phase [deg]")
    am.grid(True, which="major", alpha=0.3)
    ap.grid(True, which="major", alpha=0.3)
    am.legend(frameon=False, loc="lower left")
    if coherence is not None:
        ac = axes[2]
        ac.semilogx(f, np.asarray(coherence, dtype=float), color="#2ca02c", lw=0.8)
        ac.set_ylim(0, 1.05)
        ac.set_ylabel("coherence")
        ac.grid(True, which="major", alpha=0.3)
    axes[-1].set_xlabel("frequency [Hz]")
    if title:
        am.set_title(title)
    return save_figure(fig, path)


def loop_bode_figure(curves, path, *, title: str = "", margins=None):
    """Bode magnitude of L, S and T (and the phase of L) for one or several loops.

    ``curves``: list of dicts with ``label``, ``f`` [Hz], ``L`` (complex), optionally ``style``
    ("-" or "o" for measured lines); S and T are formed from L. ``margins``: a Margins of the first
    curve, marked on the plot."""
    plt = _plt()
    fig, (am, ap, asn) = plt.subplots(3, 1, figsize=(7.5, 8.4), sharex=True, gridspec_kw={"height_ratios": [3, 2, 3]})
    colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"]
    for i, c in enumerate(curves):
        f = np.asarray(c["f"], dtype=float)
        L = np.asarray(c["L"], dtype=complex)
        col = c.get("color", colors[i % len(colors)])
        kw = dict(color=col, lw=1.0) if c.get("style", "-") == "-" else dict(color=col, ls="none", marker=".", ms=2.5)
        if "snr" in c:   # measured lines: those below the SNR threshold faint, their phase not shown
            good = ~(np.asarray(c["snr"], dtype=float) < c.get("min_snr", 10.0))
            if not good.all():
                am.semilogx(f[~good], 20 * np.log10(np.abs(L[~good])), color=col, ls="none", marker=".", ms=2.0,
                            alpha=0.25, label=f"L {c['label']}, SNR < {c.get('min_snr', 10.0):g}")
            f, L = f[good], L[good]
        am.semilogx(f, 20 * np.log10(np.abs(L)), label=f"L {c['label']}", **kw)
        ph = _phase(L)
        if i == 0:
            ref = (f, ph)
        elif f.size and ref[0].size:   # the same 360-degree branch as the first curve
            ph += 360.0 * np.round((np.interp(f[0], ref[0], ref[1]) - ph[0]) / 360.0)
        ap.semilogx(f, ph, **kw)
        S = 1.0 / (1.0 + L)
        kwT = dict(kw, ls="--") if c.get("style", "-") == "-" else dict(kw, marker="x")
        asn.semilogx(f, 20 * np.log10(np.abs(S)), label=f"S {c['label']}", **kw)
        asn.semilogx(f, 20 * np.log10(np.abs(L * S)), label=f"T {c['label']}", alpha=0.7, **kwT)
    am.axhline(0.0, color="k", lw=0.6)
    for k in (-180.0, -540.0):
        ap.axhline(k, color="k", lw=0.6, ls=":")
    asn.axhline(-3.0, color="k", lw=0.6, ls=":")
    if margins is not None:
        if math.isfinite(margins.gain_crossover_hz):
            am.axvline(margins.gain_crossover_hz, color="#7f7f7f", lw=0.6, ls=":")
        if math.isfinite(margins.phase_crossover_hz):
            am.axvline(margins.phase_crossover_hz, color="#7f7f7f", lw=0.6, ls=":")
        am.set_title((title + "\n" if title else "") + f"GM {margins.gain_margin_db:.2f} dB at {margins.phase_crossover_hz:.4g} Hz, "
                     f"PM {margins.phase_margin_deg:.1f}° at {margins.gain_crossover_hz:.4g} Hz, "
                     f"Ms {margins.peak_sensitivity:.2f}, bandwidth {margins.bandwidth_hz:.4g} Hz", fontsize=9)
    elif title:
        am.set_title(title)
    am.set_ylabel("|L| [dB]")
    ap.set_ylabel("arg L [deg]")
    asn.set_ylabel("|S|, |T| [dB]")
    asn.set_xlabel("frequency [Hz]")
    for a in (am, ap, asn):
        a.grid(True, which="major", alpha=0.3)
    am.legend(frameon=False, fontsize=8, loc="lower left")
    asn.legend(frameon=False, fontsize=7, loc="lower right", ncol=2)
    asn.set_ylim(bottom=max(-80.0, asn.get_ylim()[0]))
    return save_figure(fig, path)


def nyquist_figure(curves, path, *, title: str = "", radius: float = 3.0):
    """Nyquist plot of L (positive frequencies, and the mirror image dashed) around -1, clipped to
    |L| <= ``radius``, with the unit circle and the M_s circle of the first curve"""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.2, 6.0))
    colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"]
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="#bbbbbb", lw=0.6)
    for i, c in enumerate(curves):
        L = np.asarray(c["L"], dtype=complex)
        if "snr" in c:
            L = L[~(np.asarray(c["snr"], dtype=float) < c.get("min_snr", 10.0))]
        col = c.get("color", colors[i % len(colors)])
        Lc = np.where(np.abs(L) <= radius, L, np.nan)
        if c.get("style", "-") == "-":
            ax.plot(Lc.real, Lc.imag, color=col, lw=1.0, label=c["label"])
            ax.plot(Lc.real, -Lc.imag, color=col, lw=0.6, ls="--", alpha=0.5)
        else:
            ax.plot(Lc.real, Lc.imag, color=col, ls="none", marker=".", ms=2.5, label=c["label"])
        if i == 0:
            mm = float(np.min(np.abs(1.0 + L)))
            ax.plot(-1 + mm * np.cos(th), mm * np.sin(th), color=col, lw=0.6, ls=":")
    ax.plot([-1], [0], marker="+", color="k", ms=12, mew=1.5)
    ax.set_xlim(-radius, radius)
    ax.set_ylim(-radius, radius)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.legend(frameon=False, loc="upper right", fontsize=8)
    if title:
        ax.set_title(title)
    return save_figure(fig, path)


def loop_figures(analysis, folder, *, measurement=None, name: str = "loop", suffix: str = ".png") -> dict:
    """the Bode (L, S, T) and Nyquist figures of a :class:`~piezostage.analysis.LoopAnalysis`
    (and a :class:`~piezostage.analysis.LoopMeasurement` on the same axes) into ``folder``:
    ``{name}_bode{suffix}`` and ``{name}_nyquist{suffix}`` (".png" or ".svg"); returns
    {"bode": path, "nyquist": path}"""
    from pathlib import Path

    folder = Path(folder)
    curves = [{"label": "linearised", "f": analysis.f, "L": analysis.L}]
    if measurement is not None:
        curves.append({"label": f"measured ({measurement.injection} injection)", "f": measurement.f, "L": measurement.L,
                       "style": "o", "snr": measurement.snr, "min_snr": measurement.min_snr})
    kind = analysis.controller.kind
    return {"bode": loop_bode_figure(curves, folder / f"{name}_bode{suffix}", title=f"{kind} loop", margins=analysis.margins),
            "nyquist": nyquist_figure(curves, folder / f"{name}_nyquist{suffix}", title=f"{kind} loop gain")}


def controller_loops(controllers: dict, stage, folder, *, measure: bool = True, true: bool = True, **measure_options) -> dict:
    """Loop analysis of each controller on ``stage``, with its figures, for a report section.

    ``controllers``: name -> controller; returns name -> {"margins": linearised Margins.as_dict(),
    "measured": measured margins (or None), "stable": bool, "bode": path, "nyquist": path}.
    ``true``: analyse the stage's simulated plant (mismatch applied); ``measure``: also measure each
    loop on the stage by multisine injection (options to :func:`~piezostage.deploy.measure_loop`).
    """
    from pathlib import Path

    from ..analysis import loop_analysis
    from ..deploy.measure import measure_loop

    folder = Path(folder)
    out = {}
    for name, ctrl in controllers.items():
        la = loop_analysis(ctrl, stage, true=true)
        me = measure_loop(ctrl, stage, **measure_options) if measure else None
        figs = loop_figures(la, folder, measurement=me, name=f"loop_{name}")
        out[name] = {"margins": la.margins.as_dict(), "measured": None if me is None else me.margins.as_dict(),
                     "stable": la.stable, "exact": la.controller.exact, **figs}
    return out
