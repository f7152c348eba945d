"""The controller protocol and the kernel bundle behind every controller.

Every controller in piezostage is a small Python object over a *kernel bundle*: a packed parameter
vector, a state vector and one compiled pure function ``step(p, s, y, r, r_dot, r_ddot) -> u``.
:meth:`KernelController.step` calls exactly that function, and the simulator's fused loop calls the
same function, so the two can never drift apart.

Units (SI): ``y`` and ``r`` in m, ``r_dot`` in m/s, ``r_ddot`` in m/s^2, the return value in V
(DAC level). When ``r_dot`` / ``r_ddot`` are not given (``None``, passed to the kernel as NaN), the
kernel derives them from the reference samples by backward differences (see
:func:`~piezostage.controllers._common.ref_derivatives`).

Safe action on a non-finite measurement: every kernel holds its last output voltage (the first
sample's safe output is the controller's ``u_safe``) and leaves its state untouched.

After the family's kernel, every step runs the compiled supervisor
(:mod:`piezostage.controllers.supervisor`): on by default with bounds derived from the design,
``controller.supervisor = Supervisor.off()`` disables it; ``tripped`` / ``trip_time`` / ``trip_cause``
report its status.

Before the family's kernel, every step runs the compiled repetitive stage
(:mod:`piezostage.controllers.repetitive`), off by default: ``controller.repetitive =
RepetitiveParams(period=T)`` makes it learn the periodic error online and modify the reference the
kernel gets (the supervisor still checks the unmodified reference).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import sys
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._validation import real
from ..errors import ParameterError
from . import repetitive as _repetitive
from . import supervisor as _supervisor

__all__ = ["Controller", "KernelBundle", "KernelController", "check_gain_fields"]


def check_gain_fields(cls, d: dict, what: str) -> None:
    """a gain set's ``from_dict``: every key of ``d`` must be a field of the dataclass ``cls``"""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ParameterError(f"unknown {what} gain field(s) {unknown}; expected some of {sorted(names)}")


@runtime_checkable
class Controller(Protocol):
    """What a real-time loop needs from a controller."""

    dt: float

    def reset(self) -> None:
        """return to the initial state (identical runs after every reset)"""

    def step(self, y: float, r: float, r_dot: float | None = None, r_ddot: float | None = None) -> float:
        """one control period: measurement y [m], reference r [m] (and derivatives) -> voltage [V]

        ``r_dot`` [m/s] and ``r_ddot`` [m/s^2]: the reference's derivatives (None: derived).
        """


@dataclass(frozen=True)
class KernelBundle:
    """Packed parameters, initial state and the compiled step function of a controller."""

    step: Any
    """compiled ``step(p, s, y, r, r_dot, r_ddot) -> u`` (numba dispatcher)"""
    params: np.ndarray
    """packed parameters (float64, 1-D)"""
    state0: np.ndarray
    """initial state (float64, 1-D)"""
    monitors: dict
    """name -> index into the state of quantities worth recording (e.g. the adaptive gain)"""

    def __post_init__(self):
        p = np.ascontiguousarray(self.params, dtype=np.float64)
        s = np.ascontiguousarray(self.state0, dtype=np.float64)
        if p.ndim != 1 or s.ndim != 1:
            raise ValueError("kernel params and state must be 1-D")
        p.setflags(write=False)
        s.setflags(write=False)
        object.__setattr__(self, "params", p)
        object.__setattr__(self, "state0", s)

    def __reduce__(self):
        # numba pickles a dispatcher by value: in another process (a Dask worker, a process pool) it
        # would come back as a new dispatcher, which is not the built-in kernel the cached compiled
        # loops know, and every such process would compile an uncached loop for minutes. A step that
        # its module holds goes by reference (with the by-value dispatcher as the fallback, for a
        # module the other process cannot import).
        return _rebuild_bundle, (_step_reference(self.step), self.step, self.params, self.state0, self.monitors)


def _step_reference(step) -> tuple[str, str] | None:
    """(module, name) under which ``step`` is importable as the same object, or None"""
    f = getattr(step, "py_func", step)
    mod, name = getattr(f, "__module__", None), getattr(f, "__qualname__", "")
    if not mod or mod == "__main__" or "." in name or "<" in name:
        return None
    m = sys.modules.get(mod)
    return (mod, name) if m is not None and getattr(m, name, None) is step else None


def _rebuild_bundle(ref, step, params, state0, monitors) -> KernelBundle:
    """unpickle a :class:`KernelBundle`: its step by reference when it resolves to the same kernel"""
    if ref is not None:
        try:
            found = getattr(importlib.import_module(ref[0]), ref[1])
        except (ImportError, AttributeError):
            found = None
        if found is not None and getattr(found, "py_func", None) is not None:
            step = found
    return KernelBundle(step, params, state0, monitors)


class KernelController:
    """Base class: the :class:`Controller` protocol on top of a :class:`KernelBundle`.

    Subclasses build the bundle from their gains and call ``super().__init__(bundle, dt)``.
    """

    kind: str = "controller"

    def __init__(self, bundle: KernelBundle, dt: float):
        self._bundle = bundle
        self.dt = real("dt", dt, positive=True)
        self._p = np.array(bundle.params)  # kernels never write p; a private copy keeps them honest
        self._state = np.array(bundle.state0)
        gains = getattr(self, "gains", None)
        fam = None if gains is None else _family_of(type(gains))
        self.supervisor = (_supervisor.Supervisor.off() if fam is None
                           else _supervisor.default_supervisor(gains, bundle.params, fam.params))
        self.repetitive = None

    # -- protocol -------------------------------------------------------------------------------
    def reset(self) -> None:
        self._state[:] = self._bundle.state0
        self._w[:] = self._w0
        self._m[:] = self._m0

    def step(self, y, r, r_dot=None, r_ddot=None) -> float:
        """one control period: measurement ``y`` [m], reference ``r`` [m], ``r_dot`` [m/s], ``r_ddot`` [m/s^2]
        (None: derived by the kernel) -> voltage [V]; the repetitive stage runs before the kernel, the
        supervisor after it
        """
        rd = math.nan if r_dot is None else float(r_dot)
        rdd = math.nan if r_ddot is None else float(r_ddot)
        y, r = float(y), float(r)
        s = self._state
        rc = _repetitive.repeat(self._g, self._m, y, r, rd, rdd)
        u = self._bundle.step(self._p, s, y, rc, rd, rdd)
        return float(_supervisor.supervise(self._q, self._w, y, r, u, s[self._watch] if self._watch >= 0 else 0.0))

    # -- the supervisor ---------------------------------------------------------------------------
    @property
    def supervisor(self):
        """the :class:`~piezostage.controllers.supervisor.Supervisor` run after every step"""
        return self._sup

    @supervisor.setter
    def supervisor(self, sup) -> None:
        if sup is None:
            sup = _supervisor.Supervisor.off()
        if not isinstance(sup, _supervisor.Supervisor):
            raise ParameterError(f"supervisor must be a Supervisor or None, got {type(sup).__name__}")
        q = sup.pack(1.0 / self.dt, self._bundle.monitors)
        q.setflags(write=False)
        self._sup, self._q, self._w0 = sup, q, sup.state0()
        self._w0.setflags(write=False)
        self._w = np.array(self._w0)
        self._watch = int(q[_supervisor.SUP_PARAMS["WATCH"]])

    # -- the repetitive stage --------------------------------------------------------------------
    @property
    def repetitive(self):
        """the :class:`~piezostage.controllers.repetitive.RepetitiveParams` of the stage run before every
        step (None: off); setting it (RepetitiveParams, a dict, a period [s] or None) empties its memory"""
        return self._rc

    @repetitive.setter
    def repetitive(self, rc) -> None:
        rc = _repetitive.as_repetitive(rc)
        if rc is None:
            g, m0 = _repetitive.off_kernel()
        else:
            g, m0 = rc.pack(1.0 / self.dt), rc.state0(1.0 / self.dt)
        g.setflags(write=False)
        m0.setflags(write=False)
        self._rc, self._g, self._m0 = rc, g, m0
        self._m = np.array(m0)

    @property
    def repetitive_kernel(self) -> tuple:
        """(packed parameters, initial state) of the repetitive stage (read-only arrays)"""
        return self._g, self._m0

    @property
    def supervisor_kernel(self) -> tuple:
        """(packed parameters, initial state) of the supervisor (read-only arrays)"""
        return self._q, self._w0

    @property
    def trip_cause(self) -> str:
        """why the supervisor tripped ("" when it has not)"""
        return _supervisor.TRIP_CAUSES[_supervisor.status_of(self._w)[0]]

    @property
    def tripped(self) -> bool:
        """True once the supervisor has switched to its safe action (until ``reset()``)"""
        return _supervisor.status_of(self._w)[0] != 0

    @property
    def trip_time(self) -> float:
        """time of the trip since the last ``reset()`` [s] (NaN when not tripped)"""
        code, k = _supervisor.status_of(self._w)
        return k * self.dt if code else math.nan

    # -- for the simulator ----------------------------------------------------------------------
    @property
    def kernel(self) -> KernelBundle:
        """the compiled kernel bundle the simulator runs"""
        return self._bundle

    @property
    def state(self) -> np.ndarray:
        """a copy of the current state vector"""
        return self._state.copy()

    def _load_state(self, s, w, m=None) -> None:
        """leave the controller in the final state of a compiled run (controller, supervisor and
        repetitive-stage rows, possibly zero-padded)"""
        self._state[:] = s[: self._state.shape[0]]
        self._w[:] = w[: self._w.shape[0]]
        if m is not None:
            self._m[:] = m[: self._m.shape[0]]

    def monitor(self, name: str) -> float:
        """current value of a monitored state quantity (see ``kernel.monitors``)

        ``name``: a key of ``kernel.monitors``.
        """
        return float(self._state[self._bundle.monitors[name]])

    def __repr__(self):
        return f"{type(self).__name__}(dt={self.dt!r})"


def _family_of(cls):
    from .registry import family_of

    return family_of(cls)
