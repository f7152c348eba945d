"""What a real-time loop needs from the hardware: the :class:`StageInterface` protocol, the safety
limits and the errors of the deploy sub-package.

A stage interface is four calls and a context manager, in SI units at the boundary::

    open()            connect / arm the IO (called by RealTimeLoop.run before the first period)
    read() -> y       measured displacement [m]: a float for one axis, a sequence of n_axes floats for several
    write(u)          DAC voltage [V]: a float, or a sequence of n_axes floats
    close()           leave the hardware safe and release it (called by run, also after an error)

``read`` is called at the start of every control period and ``write`` right after the controller,
within the same period (METHOD §4 timing: the voltage acts from the next period on). Both must
return quickly; any blocking inside them shows up as lateness and overruns in the recording.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .._validation import integer, real
from ..errors import ParameterError, PiezostageError

__all__ = ["StageInterface", "InterfaceBase", "SafetyLimits", "DeployError", "SafetyStopError"]


class DeployError(PiezostageError, RuntimeError):
    """Deployment failed: no C compiler, a failed build, or an interface used out of order."""


class SafetyStopError(DeployError):
    """The real-time loop stopped on a safety limit; the safe voltage was written.

    ``result`` holds the recording up to and including the sample that tripped the limit (also
    written to the recording file when one was given); ``reason`` is a short code ("y_range",
    "u_range", "nonfinite_y", "lateness", "interface").
    """

    def __init__(self, message: str, *, reason: str, sample: int, result=None):
        super().__init__(message)
        self.reason = reason
        self.sample = sample
        self.result = result


@runtime_checkable
class StageInterface(Protocol):
    """Hardware (or twin) IO of one or several axes; see the module docstring for the contract."""

    def open(self) -> None:
        """connect and arm the IO"""

    def read(self):
        """measured displacement [m] (float, or n_axes floats)"""

    def write(self, u) -> None:
        """DAC voltage [V] (float, or n_axes floats)

        ``u``: the voltage(s).
        """

    def close(self) -> None:
        """make safe and release the IO"""

    def __enter__(self): ...

    def __exit__(self, *exc): ...


class InterfaceBase:
    """Mixin: the context-manager half of :class:`StageInterface` (``with iface: ...`` opens/closes)."""

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _opt(name, v, **kw):
    return None if v is None else real(name, v, **kw)


@dataclass(frozen=True, slots=True, kw_only=True)
class SafetyLimits:
    """When :class:`~piezostage.deploy.loop.RealTimeLoop` stops: it writes ``u_safe`` and raises
    :class:`SafetyStopError`. ``None`` switches a limit off."""

    y_min: float | None = None
    """lowest admissible measurement [m]"""
    y_max: float | None = None
    """highest admissible measurement [m]"""
    u_min: float | None = None
    """lowest admissible controller output [V] (the controller clips to its own range; this is a second line)"""
    u_max: float | None = None
    """highest admissible controller output [V]"""
    max_nonfinite: int = 10
    """stop after more than this many consecutive non-finite measurements [samples] (the controller
    holds its last output meanwhile)"""
    max_lateness: float | None = None
    """stop when a period starts later than this after its deadline [s] (paced runs only)"""
    u_safe: float = 0.0
    """voltage written on a stop and at the end of a run [V]"""

    def __post_init__(self):
        for lo_name, hi_name in (("y_min", "y_max"), ("u_min", "u_max")):
            lo = _opt(lo_name, getattr(self, lo_name))
            hi = _opt(hi_name, getattr(self, hi_name))
            if lo is not None and hi is not None and not hi > lo:
                raise ParameterError(f"{hi_name} must be > {lo_name}, got {lo_name}={lo!r}, {hi_name}={hi!r}")
            object.__setattr__(self, lo_name, lo)
            object.__setattr__(self, hi_name, hi)
        object.__setattr__(self, "max_nonfinite", integer("max_nonfinite", self.max_nonfinite, low=0))
        object.__setattr__(self, "max_lateness", _opt("max_lateness", self.max_lateness, positive=True))
        us = real("u_safe", self.u_safe)
        if (self.u_min is not None and us < self.u_min) or (self.u_max is not None and us > self.u_max):
            raise ParameterError(f"u_safe must lie within [u_min, u_max] = [{self.u_min}, {self.u_max}] V, got {us!r}")
        object.__setattr__(self, "u_safe", us)

    def bounds(self) -> tuple[float, float, float, float]:
        """(y_lo, y_hi, u_lo, u_hi) with infinities for the limits that are off"""
        inf = math.inf
        return (-inf if self.y_min is None else self.y_min, inf if self.y_max is None else self.y_max,
                -inf if self.u_min is None else self.u_min, inf if self.u_max is None else self.u_max)
