"""Figures people in the field expect. Every function writes one figure atomically and returns its path.

Figures are written as SVG by default (crisp on any screen, small once dense lines are thinned to
what a screen can show, see :func:`envelope`), PNG when the path says ``.png``. The files are
byte-for-byte reproducible: no date in the metadata, a fixed salt for the SVG element ids.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from ..controllers.registry import FamilyView
from ..io import atomic_write_bytes

__all__ = ["CONTROLLER_COLORS", "FIGURE_SUFFIX", "figure_path", "save_figure", "envelope", "thin",
           "hysteresis_figure"]

#: one colour per controller (the registered families' colours, a live view), used in every figure and
#: report, and the colours of the other curves
CONTROLLER_COLORS = FamilyView("color", extra={"reference": "#000000", "measured": "#7f7f7f", "model": "#d62728"})

#: the file type of the study's figures
FIGURE_SUFFIX = ".svg"

#: the most points a drawn line keeps (two per bin: its minimum and maximum); a figure is at most
#: about 1000 CSS pixels wide, so this is at least one extreme pair per device pixel at 2x density
MAX_LINE_POINTS = 4000

#: path simplification merges segments that deviate less than half a pixel (at the figures' 100 dpi) from
#: the drawn line: invisible, and it keeps the full study's self-contained page under 5 MB (issue 17)
_SAVE_RC = {"svg.hashsalt": "piezostage", "svg.fonttype": "none", "path.simplify": True,
            "path.simplify_threshold": 0.5}
_METADATA = {".svg": {"Date": None}, ".png": {"Software": None}}


#: the house style of every figure, set before each one is drawn: a figure looks the same whichever
#: figures the process drew before it (a rerun in one process is byte-identical to the first run)
STYLE_RC = {"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8, "xtick.labelsize": 8,
            "ytick.labelsize": 8, "axes.spines.top": False, "axes.spines.right": False, "lines.linewidth": 1.0}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update(STYLE_RC)
    return plt


def figure_path(folder, stem: str) -> Path:
    """the path of figure ``stem`` in ``folder`` (``stem`` + :data:`FIGURE_SUFFIX`)"""
    return Path(folder) / f"{stem}{FIGURE_SUFFIX}"


def save_figure(fig, path, *, tight=None) -> Path:
    """render ``fig`` in memory (SVG, or PNG at 2x for a ``.png`` path), then write it atomically.

    ``tight``: None, the saved figure is cropped to what it draws (``bbox_inches="tight"``); True or a
    rect (left, bottom, right, top in figure fractions), the panels are laid out in the figure's own
    size by ``fig.tight_layout(rect=...)`` first and the figure is saved at that size, without the
    second layout pass of the crop (the figure's outer margins are then tight_layout's pad).
    The bytes depend on the figure only: the SVG carries no date and its ids come from a fixed
    salt; text stays text (``svg.fonttype = none``), so it is sharp and searchable."""
    plt = _plt()
    path = Path(path)
    fmt = path.suffix.lower() if path.suffix.lower() in _METADATA else FIGURE_SUFFIX
    buf = io.BytesIO()
    with _shared_text_metrics(), _ticks_once_per_state(fig):
        _render(fig, buf, fmt, tight)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _render(fig, buf, fmt: str, tight) -> None:
    """:func:`save_figure`'s layout and drawing of ``fig`` into ``buf``"""
    import matplotlib

    if tight is not None:
        with _tight_bboxes_once(fig):
            fig.tight_layout(**({} if tight is True else {"rect": tuple(tight)}))
        # tight_layout leaves a placeholder layout engine behind, for which savefig would lay out (draw)
        # the whole figure once more before drawing it: the layout is done, so no engine at all
        with matplotlib.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)
    with matplotlib.rc_context(_SAVE_RC), _no_layout_draw(fig, tight is None):
        fig.savefig(buf, format=fmt[1:], dpi=200 if fmt == ".png" else 100,
                    bbox_inches="tight" if tight is None else None, metadata=_METADATA[fmt])


#: text extents measured by the figures of this process: (renderer kind, rc of the fonts, text, font, math, dpi)
#: -> (width, height, descent); matplotlib keeps them per renderer, and every figure (and each of its layout
#: and drawing passes) has renderers of its own, which measure the same tick labels again
_TEXT_METRICS: dict = {}
_TEXT_METRICS_MAX = 20000


@contextlib.contextmanager
def _shared_text_metrics():
    """within: matplotlib's text measurement (``matplotlib.text._get_text_metrics_with_cache``) shared by
    the renderers of every figure this process saves. A measurement is a function of the renderer's class
    (and the class it draws through), its dpi, the font rc, the text, its font properties, whether it is math
    and the figure dpi, which the key holds: the same numbers as a measurement of its own, so the same bytes.
    Without that private function (another matplotlib) nothing is shared."""
    import matplotlib
    import matplotlib.text as mtext

    measure = getattr(mtext, "_get_text_metrics_with_cache", None)
    if measure is None or getattr(measure, "_piezostage_shared", False):
        yield
        return
    rc = matplotlib.rcParams
    fonts = tuple((k, repr(rc[k])) for k in sorted(rc) if k.startswith(("font.", "mathtext.", "text.")))

    def shared(renderer, text, fontprop, ismath, dpi):
        key = (type(renderer), type(_inner_renderer(renderer)), getattr(renderer, "dpi", None), fonts, text, fontprop.copy(), ismath, dpi)
        try:
            return _TEXT_METRICS[key]
        except KeyError:
            pass
        except TypeError:  # an unhashable property: measured as matplotlib does
            return measure(renderer, text, fontprop, ismath, dpi)
        out = measure(renderer, text, fontprop, ismath, dpi)
        if len(_TEXT_METRICS) >= _TEXT_METRICS_MAX:
            _TEXT_METRICS.clear()
        _TEXT_METRICS[key] = out
        return out

    shared._piezostage_shared = True
    mtext._get_text_metrics_with_cache = shared
    try:
        yield
    finally:
        mtext._get_text_metrics_with_cache = measure


@contextlib.contextmanager
def _ticks_once_per_state(fig):
    """within: each axis of ``fig`` places and labels its ticks (matplotlib's ``Axis._update_ticks``) once per
    state, not on every call. A save calls it many times over an unchanged axis: the layout, the draw, and
    for axes that share an axis every sibling's label placement (three Bode panels on one frequency axis:
    about nine calls per axis). The ticks are a function of what the key holds: the view interval, the axes'
    box in pixels (the tick space of the locators), the figure's dpi, the scale, the locators, the
    formatters and the ticks made so far; when any of these changes (the layout moves an axes, the crop
    shifts the figure), the ticks are placed again. The same ticks, so the same bytes
    (tests/reports/test_report_shape.py). Without that private method (another matplotlib) nothing changes."""
    axes = [axis for ax in fig.axes for axis in getattr(ax, "_axis_map", {}).values()
            if callable(getattr(axis, "_update_ticks", None)) and "_update_ticks" not in vars(axis)]

    def once(axis, update, memo):
        def placed():
            key = _tick_state(axis)
            if memo and memo[0] == key:
                return list(memo[1])
            ticks = update()
            memo[:] = [_tick_state(axis), ticks]  # the state after: the call may have made ticks
            return list(ticks)

        return placed

    with _own_methods([(axis, "_update_ticks", once(axis, axis._update_ticks, [])) for axis in axes]):
        yield


def _tick_state(axis) -> tuple:
    """what an axis's tick placement depends on (:func:`_ticks_once_per_state`); the locators and formatters
    themselves, compared by identity (they define no equality) and held by the memo, so that a replaced one
    never passes for the old one"""
    ax = axis.axes
    return (tuple(axis.get_view_interval()), tuple(ax.bbox.bounds), ax.figure.dpi, axis.get_scale(),
            axis.major.locator, axis.minor.locator, axis.major.formatter, axis.minor.formatter,
            len(axis.majorTicks), len(axis.minorTicks))


@contextlib.contextmanager
def _no_layout_draw(fig, crop: bool):
    """within: the crop of ``bbox_inches="tight"`` takes the figure's tight box without the draw matplotlib
    makes first with drawing disabled (a renderer whose ``draw_*`` methods are no-ops): that draw only lays
    out what the tight box computes itself for a figure without a layout engine (the ticks, the text, the
    legends' offsets), so the crop is the same and one of the save's two passes over every tick and label
    is left out (the bytes are those of matplotlib's own crop, tests/reports/test_report_shape.py)"""
    if not crop or fig.get_layout_engine() is not None:
        yield
        return
    draw = fig.draw

    def once(renderer, *args, **kwargs):
        if _drawing_disabled(renderer):
            return None
        return draw(renderer, *args, **kwargs)

    with _own_methods([(fig, "draw", once)]):
        yield


def _drawing_disabled(renderer) -> bool:
    """whether ``renderer`` (or the renderer a vector backend's MixedModeRenderer draws through) is in
    ``RendererBase._draw_disabled``, which sets its ``draw_*`` methods to no-ops on the instance"""
    return any("draw_path" in getattr(r, "__dict__", {}) for r in (renderer, _inner_renderer(renderer)))


def _inner_renderer(renderer):
    """the renderer a vector backend's MixedModeRenderer draws through (``renderer`` itself otherwise)"""
    return getattr(renderer, "__dict__", {}).get("_renderer", renderer)


@contextlib.contextmanager
def _tight_bboxes_once(fig):
    """within: each Axes' tight bounding box for the layout computed once per renderer. ``tight_layout``
    with a rect lays the figure out twice over the same axes (the subplot parameters change only after
    the second pass), so the second pass's boxes are those of the first."""
    memo = {}

    def once(ax, box):
        def tight(renderer=None, *args, **kwargs):
            if renderer is None or args or kwargs != {"for_layout_only": True}:
                return box(renderer, *args, **kwargs)
            key = (id(ax), id(renderer))
            if key not in memo:
                memo[key] = box(renderer, for_layout_only=True)
            return memo[key]

        return tight

    with _own_methods([(ax, "get_tightbbox", once(ax, ax.get_tightbbox)) for ax in fig.axes]):
        yield


@contextlib.contextmanager
def _own_methods(patches):
    """within: each ``(obj, name, function)`` of ``patches`` is ``obj``'s own attribute ``name``, which
    shadows its class's method; afterwards the attribute is gone and the method is the class's again"""
    for obj, name, function in patches:
        setattr(obj, name, function)
    try:
        yield
    finally:
        for obj, name, _ in patches:
            vars(obj).pop(name, None)


def envelope(t, *ys, max_points: int = MAX_LINE_POINTS) -> list:
    """thin lines over a common abscissa ``t`` for drawing: in each of ``max_points // 2`` bins keep
    the samples of each line's minimum and maximum (in time order), so every peak a reader could
    see survives. Returns ``[(t1, y1), (t2, y2), ...]``, one pair per line (lines of at most
    ``max_points`` samples are returned as they are)."""
    t = np.asarray(t)
    out = []
    for y in ys:
        y = np.asarray(y)
        n = y.shape[0]
        if n <= max_points:
            out.append((t, y))
            continue
        edges = np.linspace(0, n, max_points // 2 + 1).astype(np.int64)  # bins of >= 2 samples
        finite = np.where(np.isfinite(y), y, 0.0)
        idx = np.unique(np.concatenate(([0, n - 1], _first_in_bins(finite, edges, np.minimum),
                                        _first_in_bins(finite, edges, np.maximum))))
        out.append((t[idx], y[idx]))
    return out


def _first_in_bins(v: np.ndarray, edges: np.ndarray, extreme) -> np.ndarray:
    """the index of the first sample of each bin [edges[i], edges[i+1]) (none empty) where ``v`` takes
    the bin's ``extreme`` (np.minimum / np.maximum): np.argmin / np.argmax per bin, without a loop"""
    starts = edges[:-1]
    bin_of = np.repeat(np.arange(starts.size), np.diff(edges))
    hit = np.flatnonzero(v == extreme.reduceat(v, starts)[bin_of])
    b = bin_of[hit]
    return hit[np.concatenate(([True], b[1:] != b[:-1]))]


def thin(*xs, max_points: int = MAX_LINE_POINTS):
    """every k-th sample of each array (same k for all, last sample kept) for a parametric curve
    such as a hysteresis loop, where min/max bins of one coordinate would distort the other"""
    n = len(xs[0])
    if n <= max_points:
        return xs
    k = int(np.ceil(n / max_points))
    idx = np.unique(np.append(np.arange(0, n, k), n - 1))
    return tuple(np.asarray(x)[idx] for x in xs)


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
