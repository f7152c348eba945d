"""The loop measured on a stage through the real-time loop: :func:`measure_loop` runs the experiment of
:func:`piezostage.analysis.loop_experiment` (a multisine injected about an operating position) through
:class:`~piezostage.deploy.loop.RealTimeLoop` and estimates the loop with
:func:`piezostage.analysis.loop_measurement` (the method: :mod:`piezostage.analysis.measure`).
"""

from __future__ import annotations

import numpy as np

from ..analysis.measure import InjectedController, LoopMeasurement, loop_experiment, loop_measurement
from ..controllers.base import KernelController
from ..controllers.registry import builtin_kind
from ..errors import ParameterError
from ..models.twin import Stage, digital_twin
from .base import StageInterface
from .loop import RealTimeLoop
from .twin import TwinInterface

__all__ = ["measure_loop"]


def _interface(plant, fs, axis, seed):
    if plant is None or (isinstance(plant, str) and plant == "twin"):
        return TwinInterface(digital_twin(), fs=fs, axis=axis, seed=seed), False
    if isinstance(plant, Stage):
        return TwinInterface(plant, fs=fs, axis=axis, seed=seed), False
    if isinstance(plant, TwinInterface):
        return plant, False
    if isinstance(plant, StageInterface):
        return plant, True
    raise ParameterError(f"plant must be 'twin', a Stage or a StageInterface, got {type(plant).__name__}")


def measure_loop(controller, plant="twin", *, axis: str = "x", limits=None, seed: int = 0,
                 **experiment) -> LoopMeasurement:
    """Measure the loop of ``controller`` on ``plant`` about the position ``y0`` [m] (default 20 um).

    ``controller``: any controller (``dt``, ``reset()``, ``step()``). ``plant``: "twin" (the digital
    twin, default) or another Stage, both stepped in lockstep through :class:`TwinInterface`, or a
    hardware :class:`StageInterface` (then paced in real time). ``axis``: the measured axis of a Stage.
    ``limits``: :class:`SafetyLimits` of the loop (hardware). ``seed``: the twin's sensor noise and the
    multisine's line choice. The other keywords: as
    :func:`piezostage.analysis.loop_experiment` (every keyword the same): ``y0``, ``injection``,
    ``amplitude``, the multisine's band, period and lines, the periods averaged, the ramp, settling and
    hysteresis erasure, ``min_snr``.
    """
    exp = loop_experiment(controller, seed=seed, **experiment)
    iface, paced = _interface(plant, exp.fs, axis, seed)
    loop = RealTimeLoop(exp.controller, iface, exp.reference, exp.fs, exp.n / exp.fs, limits=limits, realtime=paced,
                        checkpoint_every=None, end_voltage="hold")
    rec = None if paced else _lockstep(exp, iface, loop)
    if rec is None:
        res = loop.run()
        rec = (res.y[:, 0], res.u[:, 0])
    # t and r as the loop records them
    return loop_measurement(exp, np.arange(loop.n_steps) * loop.dt, loop._R[:, 0, 0].copy(), *rec)


def _lockstep(exp, iface, loop):
    """(y, u) of ``loop`` (lockstep on the twin) in one compiled call (:meth:`TwinInterface.lockstep`), the
    same numbers as ``loop.run()``; None where that does not apply (a loop of several axes, a controller
    that is not a built-in kernel) or when the loop would stop on a limit (``loop.run()`` then stops as it does)"""
    ctrl, added = exp.controller, None
    if isinstance(ctrl, InjectedController):
        ctrl, added = ctrl.inner, exp.d
    if (type(iface) is not TwinInterface or iface.n_axes != 1 or len(loop.controllers) != 1
            or not isinstance(ctrl, KernelController) or builtin_kind(ctrl.kernel.step) < 0):
        return None
    iface.open()
    try:
        return iface.lockstep(ctrl, loop._R[:, 0, :], added, bounds=loop.limits.bounds())
    finally:
        iface.close()


def _signature():
    """``controller, plant, axis, limits`` and the experiment's keywords, in the order of the measurement before
    it was split (its experiment in :mod:`piezostage.analysis.measure`)"""
    import inspect

    K = inspect.Parameter.KEYWORD_ONLY
    own = list(inspect.signature(measure_loop).parameters.values())
    exp = [p for p in inspect.signature(loop_experiment).parameters.values() if p.name != "controller"]
    names = [p.name for p in exp]
    at = names.index("min_snr")
    params = own[:2] + exp[:at] + [inspect.Parameter("axis", K, default="x", annotation="str"),
                                   inspect.Parameter("limits", K, default=None)] + exp[at:]
    return inspect.Signature(params, return_annotation="LoopMeasurement")


measure_loop.__signature__ = _signature()
