"""Trials on the digital twin: the same ``run_trial(signal, cycles=, unit=)`` interface as a PI
controller's wave generator and data recorder (:class:`piezostage.deploy.pi.PIStage`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import finite_array, integer, real
from ..errors import ParameterError
from .periodic import spectral_derivatives

__all__ = ["TwinTrials", "TwinRecord"]


@dataclass(frozen=True)
class TwinRecord:
    """One trial on the twin: ``t`` [s], ``r`` the reference played [m], ``y`` the reading [m],
    ``x`` the true displacement [m], ``u`` the voltage [V], ``fs`` [Hz], ``cycles``."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    x: np.ndarray
    u: np.ndarray
    fs: float
    cycles: int


class TwinTrials:
    """Plays trials on ``plant`` (a :class:`~piezostage.models.Stage` or StageParams) under
    ``controller`` on ``axis``, each from rest; trial j draws its sensor noise from ``seed + j``.

    ``run_trial(signal, cycles=3, unit="m")``: ``signal`` one period as a 1-D array of samples at
    the controller's rate [m] (its derivatives, which model-based controllers read, are the exact
    ones of the period's trigonometric interpolant) or a :class:`~piezostage.signals.Signal` with a
    ``period`` (or give ``duration``) -> :class:`TwinRecord`.

    ``substeps``: RK4 substeps per control period (default the simulator's).
    """

    def __init__(self, plant, controller, *, axis: str = "x", seed: int = 0, substeps: int | None = None):
        self.plant, self.controller, self.axis = plant, controller, axis
        self.seed = integer("seed", seed, low=0)
        self.substeps = substeps
        self.fs = 1.0 / controller.dt
        self.trials = 0

    def run_trial(self, signal, *, cycles: int = 3, unit: str = "m", duration: float | None = None,
                  voltage=None) -> TwinRecord:
        """Play ``signal`` (one period of samples at the controller's rate, in ``unit`` "m") for ``cycles``
        periods (or ``duration`` [s]) from rest; returns the record (reading y, true x, fs).

        ``voltage``: one period [V] (as many samples as the signal's period) added to the controller's
        output, periodically from t = 0 (a feedforward on the controller's output).
        """
        from ..signals.base import Signal
        from ..simulation import simulate

        if unit != "m":
            raise ParameterError(f"twin trials play a reference in m (closed loop), got unit={unit!r}")
        cycles = integer("cycles", cycles, low=1)
        if isinstance(signal, Signal):
            period = getattr(signal, "period", None) if duration is None else real("duration", duration, positive=True)
            if period is None:
                raise ParameterError("give duration= (the signal has no period)")
            n = int(round(period * self.fs))
            one = signal.sample(n, 1.0 / self.fs)
        else:
            one = spectral_derivatives(finite_array("signal", signal, ndim=1), self.fs)
        ref = np.tile(one, (cycles, 1))
        ff = None
        if voltage is not None:
            from .feedforward import Feedforward

            v = finite_array("voltage", voltage, ndim=1)
            if v.shape[0] != one.shape[0]:
                raise ParameterError(f"voltage must hold one period of {one.shape[0]} samples, got {v.shape[0]}")
            ff = Feedforward(values=v, fs=self.fs, adds_to="u")
        res = simulate(self.plant, controller=self.controller, reference=ref, duration=ref.shape[0] / self.fs,
                       fs=self.fs, substeps=self.substeps, axis=self.axis, seed=self.seed + self.trials, feedforward=ff)
        self.trials += 1
        return TwinRecord(t=res.t, r=res.r[:, 0], y=res.y[:, 0], x=res.x[:, 0], u=res.u[:, 0], fs=res.fs, cycles=cycles)
