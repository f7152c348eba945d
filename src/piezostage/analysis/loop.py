"""The sampled loop from the linearisation: loop gain, sensitivities, margins, bandwidth (item 3).

:func:`loop_analysis` linearises the plant (:func:`~piezostage.analysis.linearize`, sampled
exactly with ZOH and dead time at the controller's rate) and the controller's own kernel
(:func:`~piezostage.analysis.linearize_controller`) about the operating point y0, and forms the
loop broken at the plant input, L(z) = K(z) P(z) with K = -du/dy, S = 1/(1 + L), T = L/(1 + L),
the margins (:func:`~piezostage.analysis.margins.loop_margins`, refined on the exact response)
and the closed-loop poles (stability of the interconnection, not only of the Nyquist test).

Which plant a model stands for in a loop (the design's reading of it, ARCHITECTURE "Models for
design"): a :class:`~piezostage.Stage` with its realism (``true=True``: the simulated plant, the
nominal parameters with the mismatch); a bare :class:`~piezostage.StageParams` with the METHOD
default chain the designs assume (one-sample delay, 3 kHz amplifier, 10 kHz sensor); an
identified model with its dead time plus the one-sample computation delay of the loop; a
:class:`LinearPlant` as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import integer, real
from ..errors import ParameterError
from .controllers import LinearController, linearize_controller
from .linearize import LinearPlant, linearize, ss_frequency_response, zoh_discretize
from .margins import Margins, loop_margins

__all__ = ["LoopAnalysis", "loop_analysis", "loop_plant", "frequency_grid", "DEFAULT_Y0"]

#: default operating position [m]: the middle of METHOD §6.1's references
DEFAULT_Y0 = 20e-6


@dataclass(frozen=True)
class LoopAnalysis:
    """The linearised sampled loop: ``f`` [Hz], complex ``L``, ``S``, ``T`` on that grid, the
    :class:`Margins`, closed-loop ``stable`` and the largest closed-loop pole magnitude, the
    linear ``plant`` and ``controller`` it came from.

    ``P`` and ``K`` the plant's and controller's responses on ``f``; ``margins``; ``max_pole`` the
    largest closed-loop pole magnitude; ``fs`` the loop's rate [Hz].
    """

    f: np.ndarray
    L: np.ndarray
    S: np.ndarray
    T: np.ndarray
    P: np.ndarray
    K: np.ndarray
    margins: Margins
    stable: bool
    max_pole: float
    plant: LinearPlant
    controller: LinearController
    fs: float

    def loop_gain(self, f_hz) -> np.ndarray:
        """exact L at ``f_hz`` [Hz]"""
        f = np.asarray(f_hz, dtype=float).ravel()
        return self.controller.frequency_response(f) * self.plant.discrete_response(f, self.fs)

    def summary(self) -> dict:
        m = self.margins.as_dict()
        m.update(stable=self.stable, max_closed_loop_pole=self.max_pole, controller=self.controller.kind,
                 controller_exact=self.controller.exact, controller_note=self.controller.note,
                 operating_point=dict(self.controller.operating_point), plant=dict(self.plant.operating_point))
        return m


def loop_plant(model, *, fs: float, axis: str = "x", y0: float = DEFAULT_Y0, true: bool = False) -> LinearPlant:
    """the linear plant that ``model`` stands for in a loop at ``fs`` (see the module docstring)

    ``axis`` of a Stage; ``y0`` [m] the operating point; ``true``: the twin's true plant instead of
    its nominal model.
    """
    from ..models.params import StageParams
    from ..models.twin import Stage

    if isinstance(model, LinearPlant):
        return model
    if isinstance(model, Stage):
        return linearize(model, axis=axis, x0=y0, fs=fs, true=true)
    if true:
        raise ParameterError(f"true=True needs a Stage (the twin), got {type(model).__name__}")
    if isinstance(model, StageParams):
        from ..controllers.design import design_model

        return linearize(design_model(model, fs, axis).stage, axis=axis, x0=y0, fs=fs)
    offset = float(getattr(model, "offset", 0.0) or 0.0)
    return linearize(model, x0=y0 - offset, fs=fs, delay_samples=1)


def frequency_grid(fs: float, plant: LinearPlant | None = None, *, f_min: float = 0.5, n: int = 3000) -> np.ndarray:
    """log grid from ``f_min`` to just below Nyquist, denser around the plant's lightly damped modes [Hz]"""
    nyq = 0.5 * fs
    f = np.geomspace(f_min, 0.999 * nyq, n)
    extra = []
    if plant is not None:
        for m in plant.modes():
            fn, z = m["f_hz"], max(m["zeta"], 1e-4)
            if fn < nyq:
                extra.append(np.linspace(max(f_min, fn * (1 - 20 * z)), min(0.999 * nyq, fn * (1 + 20 * z)), 400))
    return np.unique(np.concatenate([f] + extra))


def _closed_loop_poles(plant: LinearPlant, ctrl: LinearController, fs: float) -> np.ndarray:
    Ap, Bp, Cp, Dp = zoh_discretize(plant.A, plant.B, plant.C, plant.D, 1.0 / fs, plant.delay)
    if np.any(Dp):
        raise ParameterError("the plant has a direct feedthrough; the sampled loop would be algebraic")
    Ac, Bcy, Cc, Dcy = ctrl.A, ctrl.B[:, 1:2], ctrl.C, ctrl.D[:, 1:2]
    n_p, n_c = Ap.shape[0], Ac.shape[0]
    A = np.zeros((n_p + n_c, n_p + n_c))
    A[:n_p, :n_p] = Ap + Bp @ Dcy @ Cp
    A[:n_p, n_p:] = Bp @ Cc
    A[n_p:, :n_p] = Bcy @ Cp
    A[n_p:, n_p:] = Ac
    return np.linalg.eigvals(A)


def loop_analysis(controller, model, *, axis: str = "x", y0: float = DEFAULT_Y0, true: bool = False,
                  f_min: float = 0.5, n_points: int = 3000) -> LoopAnalysis:
    """Linear analysis of ``controller`` on ``model`` about the position ``y0`` [m].

    Parameters
    ----------
    controller : KernelController or LinearController
        the controller (its kernel is linearised) or an already linearised one.
    model : Stage, StageParams, identified model or LinearPlant
        the plant (see the module docstring).
    axis : str
        axis of a Stage.
    y0 : float
        operating position [m].
    true : bool
        Stage: analyse the simulated plant (mismatch applied) instead of the nominal model.
    f_min, n_points : float, int
        lowest frequency [Hz] and size of the log grid (plus dense points around the modes).
    """
    y0 = real("y0", y0)
    n_points = integer("n_points", n_points, low=100, high=10**6)
    f_min = real("f_min", f_min, positive=True)
    dt = controller.dt
    fs = 1.0 / dt
    plant = loop_plant(model, fs=fs, axis=axis, y0=y0, true=true)
    lc = controller if isinstance(controller, LinearController) else linearize_controller(controller, plant, y0=y0)
    f = frequency_grid(fs, plant, f_min=f_min, n=n_points)
    Ad, Bd, Cd, Dd = zoh_discretize(plant.A, plant.B, plant.C, plant.D, 1.0 / fs, plant.delay)

    def P_of(x):
        return ss_frequency_response(Ad, Bd, Cd, Dd, np.exp(2j * np.pi * np.asarray(x, dtype=float) / fs))

    def L_of(x):
        return lc.frequency_response(x) * P_of(x)

    P = P_of(f)
    K = lc.frequency_response(f)
    L = K * P
    S = 1.0 / (1.0 + L)
    T = L * S
    margins = loop_margins(f, L, exact=L_of)
    poles = _closed_loop_poles(plant, lc, fs)
    mp = float(np.max(np.abs(poles))) if poles.size else 0.0
    return LoopAnalysis(f=f, L=L, S=S, T=T, P=P, K=K, margins=margins, stable=bool(mp < 1.0), max_pole=mp,
                        plant=plant, controller=lc, fs=fs)
