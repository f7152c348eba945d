"""Simulation results: frozen containers of named arrays with fixed axes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SimulationResult", "BatchResult"]


def _ro(a):
    a = np.asarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SimulationResult:
    """One simulated run, sampled at the control instants t_k = k/fs (k = 0 .. n_steps-1).

    Axes never depend on the input: time first, then axis (``axes``), then state.

    * ``t`` (n,) [s]
    * ``r`` (n, n_ax): reference [m] (closed loop; NaN in open loop, which has none)
    * ``excitation`` (n, n_ax): the commanded open-loop voltage [V] before saturation, DAC and delay
      (open loop; NaN in closed loop, where ``u`` is the controller's output)
    * ``y`` (n, n_ax): measured displacement at t_k [m] (noise, lags, ADC)
    * ``u`` (n, n_ax): DAC voltage held on [t_k, t_{k+1}) [V] (after saturation, DAC, delay)
    * ``x`` (n, n_ax): true displacement at the sensor point at t_k [m] (platform + 2nd mode + creep)
    * ``state`` (n, n_ax, 9): true plant state, names in ``state_names``
    * ``monitors``: name -> (n, n_ax) controller quantities (e.g. the adaptive gain)
    * ``trip`` (n_ax, 2): the supervisor's (cause code, sample of the trip; -1 = none) per axis, as
      ``tripped`` / ``trip_time`` / ``trip_causes`` (``controllers.supervisor``)
    * ``substeps``: RK4 steps per control period; ``closed_loop``: whether a controller ran;
      ``meta``: what the run was asked (plant, controller, seeds)
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    x: np.ndarray
    state: np.ndarray
    state_names: tuple
    axes: tuple
    fs: float
    substeps: int
    closed_loop: bool
    monitors: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    trip: np.ndarray | None = None
    excitation: np.ndarray | None = None

    def __post_init__(self):
        if self.excitation is None:  # no open-loop excitation given: all NaN, with r's shape
            object.__setattr__(self, "excitation", np.full(np.shape(self.r), np.nan))
        for name in ("t", "r", "excitation", "y", "u", "x", "state"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        object.__setattr__(self, "monitors", {k: _ro(v) for k, v in self.monitors.items()})
        trip = np.tile([0, -1], (self.y.shape[1], 1)) if self.trip is None else np.asarray(self.trip, dtype=np.int64)
        object.__setattr__(self, "trip", _ro(trip))

    @property
    def tripped(self) -> np.ndarray:
        """(n_ax,) bool: the supervisor switched to its safe action on that axis"""
        return self.trip[:, 0] != 0

    @property
    def trip_time(self) -> np.ndarray:
        """(n_ax,) time of the supervisor's trip [s] (NaN where it did not trip)"""
        return np.where(self.tripped, self.trip[:, 1] / self.fs, np.nan)

    @property
    def trip_causes(self) -> tuple:
        """per axis, why the supervisor tripped ("" where it did not)"""
        from ..controllers.supervisor import TRIP_CAUSES

        return tuple(TRIP_CAUSES[int(c)] for c in self.trip[:, 0])

    @property
    def n_steps(self) -> int:
        return self.t.shape[0]

    def axis_index(self, axis: str) -> int:
        """the column of ``axis`` ("x", "y" or "z") in the arrays"""
        try:
            return self.axes.index(axis)
        except ValueError:
            raise KeyError(f"axis {axis!r} was not simulated; simulated axes: {self.axes}") from None

    @property
    def error(self) -> np.ndarray:
        """tracking error e = x - x_d on the true displacement [m] (closed loop only: an open-loop run has
        no reference and raises SimulationError)"""
        if not self.closed_loop:
            from ..errors import SimulationError

            raise SimulationError("an open-loop run has no reference, so no tracking error; its input is .excitation [V]")
        return self.x - self.r

    def columns(self, axis: str | None = None) -> dict[str, np.ndarray]:
        """the user-facing columns of one axis: ``t_s, u_V, x_um, y_um`` (and ``r_um`` in closed loop)"""
        i = 0 if axis is None else self.axis_index(axis)
        cols = {"t_s": self.t, "u_V": self.u[:, i], "x_um": self.x[:, i] * 1e6, "y_um": self.y[:, i] * 1e6}
        if self.closed_loop:
            cols["r_um"] = self.r[:, i] * 1e6
        return cols

    def to_csv(self, path, axis: str | None = None):
        """write :meth:`columns` as CSV (header line, one row per control sample), atomically

        ``path``: the file; ``axis``: one axis only (default all).
        """
        from ..io import write_csv

        return write_csv(path, self.columns(axis))

    def to_npz(self, path, axis: str | None = None):
        """write :meth:`columns` as NPZ (same names as keys), atomically

        ``path``: the file; ``axis``: one axis only (default all).
        """
        from ..io import write_npz

        return write_npz(path, self.columns(axis))

    def window(self, t_start: float) -> np.ndarray:
        """boolean mask of samples with t >= t_start"""
        return self.t >= t_start - 1e-12


@dataclass(frozen=True)
class BatchResult:
    """A batched run of one axis over n_b plants: ``x`` and ``u`` are (n, n_b) (0 rows when only
    metrics were recorded).

    ``t`` (n,) [s], ``r`` (n,) reference [m], ``status`` (n_b,) per draw ("ok" or why it failed),
    ``fs`` [Hz], ``substeps`` RK4 steps per period.
    """

    t: np.ndarray
    r: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: np.ndarray
    fs: float
    substeps: int
    trip: np.ndarray | None = None
    """(2, n_b): the supervisor's (cause code, sample of the trip; -1 = none) per draw"""
    metrics: dict | None = None
    """``record="metrics"``: name -> (n_b,) streamed per-draw metrics (``simulate_batch``); x and u
    then have 0 rows"""

    def __post_init__(self):
        for name in ("t", "r", "x", "u", "status"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        if self.metrics is not None:
            object.__setattr__(self, "metrics", {k: _ro(v) for k, v in self.metrics.items()})
        n_b = self.x.shape[1]
        trip = np.tile([[0], [-1]], (1, n_b)) if self.trip is None else np.asarray(self.trip, dtype=np.int64)
        object.__setattr__(self, "trip", _ro(trip))

    @property
    def tripped(self) -> np.ndarray:
        """(n_b,) bool: the supervisor switched to its safe action in that draw"""
        return self.trip[0] != 0

    @property
    def trip_time(self) -> np.ndarray:
        """(n_b,) time of the supervisor's trip [s] (NaN where it did not trip)"""
        return np.where(self.tripped, self.trip[1] / self.fs, np.nan)

    @property
    def n_batch(self) -> int:
        return self.x.shape[1]
