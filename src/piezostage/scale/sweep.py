"""Tuning sweeps: a grid of design options or gains, each point evaluated over a Monte Carlo set.

Every grid point runs on the same draws (plant and noise of draw b fixed by (seed, b)): common
random numbers, so differences between points are differences of the controllers, not of the luck
of the draw.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import io as pio
from ..errors import DesignError, ParameterError
from ._study import (
    _normalise,
    check_controller,
    run_study,
    settings,
    summarise,
    table_text,
)
from ._work import METRIC_UNITS, METRICS, STATUS_NAMES

__all__ = ["sweep", "SweepResult", "grid_points"]


def grid_points(grid) -> list[dict]:
    """the points of ``grid``: a dict name -> sequence of values (the Cartesian product, last name
    fastest) or a sequence of dicts (used as given)"""
    if isinstance(grid, dict):
        if not grid:
            raise ParameterError("grid must name at least one design option or gain, e.g. {'bandwidth': [200, 300]}")
        names = list(grid)
        values = []
        for k in names:
            v = grid[k]
            v = list(v) if isinstance(v, (list, tuple, np.ndarray, range)) else None
            if not v:
                raise ParameterError(f"grid[{k!r}] must be a non-empty sequence of values, got {grid[k]!r}")
            values.append(v)
        return [dict(zip(names, combo)) for combo in itertools.product(*values)]
    if isinstance(grid, (list, tuple)) and grid and all(isinstance(p, dict) for p in grid):
        return [dict(p) for p in grid]
    raise ParameterError(f"grid must be a dict of name -> values or a non-empty list of dicts, got {type(grid).__name__}")


@dataclass(frozen=True)
class SweepResult:
    """The grid points of a sweep and each point's per-draw metrics.

    * ``points`` tuple of dicts, the grid values of each point
    * ``design_status`` (n_points,) "ok" or the design's error message (no draws run)
    * ``metrics`` name -> (n_points, n_draws) (NaN where a draw failed or the design failed); names
      and units as :class:`MonteCarloResult`
    * ``status`` (n_points, n_draws) per-draw status ("design_failed" for a failed design)
    * ``draw`` (n_draws,) draw indices, the same plants for every point
    * ``spec`` the sweep's specification (what :func:`sweep` was asked)
    """

    points: tuple
    design_status: np.ndarray
    draw: np.ndarray
    metrics: dict
    status: np.ndarray
    spec: dict = field(repr=False)

    @property
    def n_points(self) -> int:
        return len(self.points)

    def point_summary(self, i: int) -> dict:
        """the Monte Carlo summary of point ``i`` (as :meth:`MonteCarloResult.summary`), or None if its design failed"""
        if self.design_status[i] != "ok":
            return None
        return summarise({k: v[i] for k, v in self.metrics.items()}, self.status[i], self.draw)

    def best(self, metric: str = "e_max_permille", statistic: str = "q95") -> int:
        """index of the point with the smallest ``statistic`` ("mean", "q50", "q95", "q99", "max") of
        ``metric``; points with a failed draw or a failed design are never the best"""
        if metric not in METRICS:
            raise ParameterError(f"metric must be one of {', '.join(METRICS)}; got {metric!r}")
        stats = ("mean", "q05", "q50", "q95", "q99", "max")
        if statistic not in stats:
            raise ParameterError(f"statistic must be one of {', '.join(stats)}; got {statistic!r}")
        scores = []
        for i in range(self.n_points):
            s = self.point_summary(i)
            good = s is not None and s["n_failed"] == 0 and s["metrics"][metric] is not None
            scores.append(s["metrics"][metric][statistic] if good else np.inf)
        if not np.isfinite(min(scores)):
            raise ParameterError("no grid point ran every draw to the end: there is no best point")
        return int(np.argmin(scores))

    def columns(self) -> dict:
        """sweep.csv: one row per point with its grid values, design status, failure count and the
        mean, q95 and max of every metric"""
        names = list(dict.fromkeys(k for p in self.points for k in p))
        cols = {k: np.array([p.get(k, np.nan) for p in self.points], dtype=object) for k in names}
        cols["design_status"] = np.array(["ok" if s == "ok" else "design_failed" for s in self.design_status])
        cols["n_failed"] = np.array([np.sum(self.status[i] != "ok") for i in range(self.n_points)])
        for m in METRICS:
            for stat in ("mean", "q95", "max"):
                vals = []
                for i in range(self.n_points):
                    s = self.point_summary(i)
                    vals.append(np.nan if s is None or s["metrics"][m] is None else s["metrics"][m][stat])
                cols[f"{m}_{stat}"] = np.array(vals, dtype=float)
        return cols

    def to_csv(self, path):
        """write :meth:`columns` atomically (``nan`` where a statistic is undefined)

        ``path``: the file written.
        """
        return pio.atomic_write_text(path, table_text(self.columns()))

    def draws_to_csv(self, path):
        """one row per (point, draw): point, draw, status and the metrics

        ``path``: the file written (atomically).
        """
        i, b = np.meshgrid(np.arange(self.n_points), np.arange(self.draw.size), indexing="ij")
        cols = {"point": i.ravel(), "draw": self.draw[b.ravel()], "status": self.status.ravel()}
        cols.update({k: v.ravel() for k, v in self.metrics.items()})
        return pio.atomic_write_text(path, table_text(cols))

    def to_json(self, path):
        """write the spec, the points with their design status and per-point summaries, atomically

        ``path``: the file written.
        """
        pts = [{"point": i, "values": _normalise(p), "design_status": str(self.design_status[i]),
                "summary": self.point_summary(i)} for i, p in enumerate(self.points)]
        return pio.write_json(path, {"spec": self.spec, "metric_units": METRIC_UNITS, "points": pts})


def sweep(design, grid, *, reference, duration: float, uncertainty=None, draws: int = 1, seed: int = 0,
          plant=None, axis: str = "x", realism=None, fs: float | None = None, substeps: int | None = None,
          window: float | None = None, chunk_draws: int = 32, backend="local", workers: int | None = None,
          threads: int | None = None, out=None, resume: bool = False, overwrite: bool = False,
          progress=None) -> SweepResult:
    """Evaluate a grid of design options or gains, each point over the same Monte Carlo set.

    ``design``: a callable ``design(**point) -> controller`` (e.g. a :class:`Designer`, or your own
    function); ``grid``: a dict name -> values (Cartesian product) or a list of dicts. The designs
    run here, in this process, before the simulations are distributed; a design that raises
    :class:`DesignError` (a rule the point breaks) is recorded as that point's ``design_status``,
    no draws are run for it, and the sweep goes on; a ParameterError (a mistake in the grid) is
    raised at once, naming the point. ``uncertainty`` None with ``draws=1`` evaluates each
    point on the nominal plant only. ``fs`` defaults to the first designed controller's rate. The
    other arguments are those of :func:`monte_carlo` (``out`` holds spec.json, chunks/, sweep.csv,
    draws.csv and summary.json).

    ``reference`` and ``duration`` [s] of each run; ``seed`` of the draws; ``axis``, ``realism``,
    ``substeps``, ``window`` [s] as in :func:`~piezostage.scale.monte_carlo`; ``chunk_draws``, ``backend``
    ("local", "processes" or a Dask address), ``workers``, ``threads``: how the work is split;
    ``resume``/``overwrite`` an existing ``out`` folder; ``progress``: a callback.
    """
    if not callable(design):
        raise ParameterError(f"design must be callable as design(**point) -> controller, got {type(design).__name__}")
    points = grid_points(grid)
    ctrls, statuses = [], []
    for p in points:
        try:
            c = design(**p)
        except ParameterError as exc:
            raise ParameterError(f"grid point {p}: {exc}") from None
        except DesignError as exc:
            ctrls.append(None)
            statuses.append(f"{type(exc).__name__}: {exc}")
            continue
        ctrls.append(c)
        statuses.append("ok")
    first = next((c for c in ctrls if c is not None), None)
    if first is None:
        raise DesignError(f"every one of the {len(points)} grid point designs failed; the first: {statuses[0]}")
    if fs is None:
        fs = 1.0 / first.dt
    s = settings(plant=plant, axis=axis, uncertainty=uncertainty, realism=realism, reference=reference,
                 duration=duration, fs=fs, substeps=substeps, draws=draws, seed=seed, window=window,
                 chunk_draws=chunk_draws, threads=threads)
    for i, c in enumerate(ctrls):
        if c is not None:
            check_controller(f"the design of grid point {i} ({points[i]})", c, s.fs)
    extra = {"points": _normalise(points)}
    from ._study import study_lock

    with study_lock(out):
        arrs = run_study("sweep", s, ctrls, extra, out=out, resume=resume, overwrite=overwrite, backend=backend,
                         workers=workers, progress=progress)
        n_p, n_d = len(points), s.draws
        metrics = {k: np.full((n_p, n_d), np.nan) for k in METRICS}
        status = np.full((n_p, n_d), "design_failed", dtype=object)
        for i, a in enumerate(arrs):
            if a is None:
                continue
            for k in METRICS:
                metrics[k][i] = a[k]
            status[i] = [STATUS_NAMES.get(int(c), str(int(c))) for c in a["status"]]
        from ._study import controller_record

        spec = _normalise({"kind": "sweep", **s.spec(), **extra, "design_status": statuses,
                           "controllers": [None if c is None else controller_record(c) for c in ctrls]})
        res = SweepResult(points=tuple(points), design_status=np.array(statuses, dtype=object),
                          draw=np.arange(n_d), metrics=metrics, status=status.astype(str), spec=spec)
        if out is not None:
            res.to_csv(Path(out) / "sweep.csv")
            res.draws_to_csv(Path(out) / "draws.csv")
            res.to_json(Path(out) / "summary.json")
    return res
