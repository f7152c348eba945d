"""The model's view of the repetitive stage (:mod:`piezostage.controllers.repetitive`): its convergence
figure and the lead that minimises it.

The stage changes the reference's *value* only (the derivatives given to the controller stay), so
the loop it learns through is T_v(f), the response of the reading to the reference's value with the
derivatives held (:func:`repetitive_response`: the linearised closed loop of a controller whose
kernel sees the given derivatives at 0). The learning converges, period after period, when

    rho = max_f |Q(f)| |1 - k_r e^{j 2 pi f L / fs} T_v(f)| < 1

over 0 < f < fs/2 (Q the stage's zero-phase FIR; a sufficient condition for the linearised loop;
rho close to 1 means slow learning at some frequency, > 1 growth there). :func:`repetitive_rho`
computes it, :func:`design_repetitive` picks the lead L that minimises it.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import integer
from ..controllers.repetitive import RepetitiveParams, q_filter
from ..errors import ParameterError

__all__ = ["repetitive_response", "repetitive_rho", "design_repetitive"]


def _value_only(controller):
    """a controller running ``controller``'s kernel with the reference's derivatives given as 0 (the
    loop the repetitive stage sees about a rest point); its stiffness estimate frozen like the analysis does"""
    import numba as nb

    from ..controllers.base import KernelBundle, KernelController

    if not isinstance(controller, KernelController):
        raise ParameterError(f"controller must be a piezostage controller (KernelController), got "
                             f"{type(controller).__name__}")
    frozen = getattr(controller, "frozen_for_linearization", None)
    if callable(frozen):
        controller = frozen()
    inner = controller.kernel.step

    @nb.njit
    def held(p, s, y, r, r_dot, r_ddot):
        return inner(p, s, y, r, 0.0, 0.0)

    b = controller.kernel
    return KernelController(KernelBundle(step=held, params=b.params, state0=b.state0, monitors=b.monitors),
                            controller.dt)


def repetitive_response(controller, model, *, axis: str = "x", y0: float | None = None, true: bool = False):
    """T_v(f): the response of the reading to the value of the reference (derivatives held) of
    ``controller`` on ``model`` (a Stage, StageParams or identified model), linearised about ``y0`` [m],
    as a function of f [Hz]

    ``axis`` of a Stage; ``true``: linearise the twin's true plant instead of its nominal model.
    """
    from .ilc import closed_loop_response

    return closed_loop_response(_value_only(controller), model, axis=axis, y0=y0, true=true)


def repetitive_rho(params: RepetitiveParams, response, fs: float, *, n_points: int = 4000) -> float:
    """the convergence figure rho of the stage ``params`` at ``fs`` [Hz] on the loop ``response`` (T_v
    of :func:`repetitive_response`, a function of f [Hz]), over ``n_points`` frequencies in (0, fs/2]"""
    if not isinstance(params, RepetitiveParams):
        raise ParameterError(f"params must be RepetitiveParams, got {type(params).__name__}")
    n_points = integer("n_points", n_points, low=16)
    params.pack(fs)  # a stage that cannot be realised at fs is an error here too
    q = q_filter(params.cutoff, fs)
    i = np.arange(q.shape[0]) - (q.shape[0] - 1) // 2
    f = np.linspace(fs / 2 / n_points, fs / 2, n_points)
    Q = np.cos(2 * math.pi * np.outer(f, i) / fs) @ q
    T = np.asarray(response(f), dtype=complex)
    return float(np.max(np.abs(Q * (1.0 - params.gain * np.exp(2j * math.pi * f * params.lead / fs) * T))))


def design_repetitive(controller, model, period: float, *, leads=range(0, 41), axis: str = "x",
                      y0: float | None = None, **settings) -> tuple[RepetitiveParams, float]:
    """(RepetitiveParams, rho): the stage for references of ``period`` [s] around ``controller`` on
    ``model``, its lead the one of ``leads`` [samples] with the smallest rho (the other settings
    ``settings``: gain, cutoff [Hz], sensor_bandwidth [Hz])

    ``axis``, ``y0`` [m]: as for :func:`repetitive_response`.
    """
    if "lead" in settings:
        raise ParameterError("design_repetitive chooses the lead; give the candidates as leads=")
    leads = [integer("lead", v, low=0) for v in leads]
    if not leads:
        raise ParameterError("leads must name at least one lead [samples]")
    fs = 1.0 / controller.dt
    T = repetitive_response(controller, model, axis=axis, y0=y0)
    best = None
    for lead in leads:
        p = RepetitiveParams(period=period, lead=lead, **settings)
        rho = repetitive_rho(p, T, fs)
        if best is None or rho < best[1]:
            best = (p, rho)
    return best
