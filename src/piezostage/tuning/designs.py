"""Each controller family's design above the simulator.

A family's record (:mod:`piezostage.controllers.registry`) holds its design at the controllers' layer: the
rule design (METHOD §3.8 for the AISMC, §5 for B1-B3). Where a design runs the simulator (the AISMC's
bandwidth search, B3's open-loop record) the module of :mod:`piezostage.tuning` that holds it says so once,
beside the function: ``provide("aismc", design=design_aismc)``. :func:`family` is the record with what tuning
provides in place (the design of ``ps.design_aismc``, ``piezostage design``, sweeps and the study);
:func:`families` every registered family that way. A family tuning provides nothing for (B1, B2, a user's
own) is its record unchanged.

:class:`Designer` is the picklable ``point -> controller`` of a tuning sweep (:func:`piezostage.scale.sweep`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

from ..controllers import registry
from ..controllers.registry import ControllerFamily
from ..controllers.serialization import controller_from_gains
from ..errors import ParameterError

__all__ = ["provide", "family", "families", "Designer"]

#: what tuning may provide for a family: its design and the design inputs measured on the plant
PROVIDED_FIELDS = ("design", "plant_inputs")
_PROVIDED: dict[str, dict] = {}


def provide(name: str, **fields: Callable) -> None:
    """tuning's design of the registered family ``name``: ``design=`` (``design(model, *, fs, ...) -> gains``)
    and/or ``plant_inputs=`` (as :attr:`ControllerFamily.plant_inputs`), in place of the record's in
    :func:`family`"""
    unknown = sorted(set(fields) - set(PROVIDED_FIELDS))
    if unknown or not fields or not all(callable(f) for f in fields.values()):
        raise ParameterError(f"provide({name!r}, ...) takes functions for {', '.join(PROVIDED_FIELDS)}; got "
                             f"{ {k: type(v).__name__ for k, v in fields.items()} }")
    _PROVIDED[registry.family(name).name] = dict(fields)


def family(name: str) -> ControllerFamily:
    """the registered family ``name`` (a ParameterError lists the known ones), with tuning's design in place
    of the record's where :func:`provide` gave one"""
    fam = registry.family(name)
    extra = _PROVIDED.get(fam.name)
    return dataclasses.replace(fam, **extra) if extra else fam


def families() -> tuple[ControllerFamily, ...]:
    """every registered family as :func:`family` gives it, in registration order"""
    return tuple(family(n) for n in registry.names())


@dataclass(frozen=True, slots=True, kw_only=True)
class Designer:
    """A picklable ``point -> controller`` for :func:`piezostage.scale.sweep`.

    ``kind``: a registered controller family, designed by its design (:func:`family`: tuning's design by
    simulation where it has one) with ``design(model, fs=fs, **fixed, **point)`` ("aismc": ``ps.design_aismc``,
    e.g. ``bandwidth`` [Hz] and the boundary-layer gain ``a`` [1/s]; "pid", "smc", "smc-pi":
    ``ps.design_pid`` / ``ps.design_smc`` / ``ps.design_smc_pi`` likewise), or "gains": ``base`` is a gain
    set (AISMCGains, PIDGains, SMCGains) and each point replaces some of its fields (e.g. PID ``kp``, ``ki``
    [V/m, V/(m s)]).
    """

    kind: str
    model: object = None
    """design model (StageParams, Stage or identified model) for the design kinds"""
    fs: float = 20000.0
    """design rate [Hz]"""
    fixed: dict = field(default_factory=dict)
    """options passed to every design call"""
    base: object = None
    """the gain set a "gains" sweep modifies"""

    def __post_init__(self):
        kinds = registry.names() + ("gains",)
        if self.kind not in kinds:
            raise ParameterError(f"Designer kind must be one of {', '.join(kinds)}; got {self.kind!r}")
        if self.kind == "gains":
            if self.base is None or not dataclasses.is_dataclass(self.base):
                raise ParameterError(f"a 'gains' Designer needs base= a gain set (e.g. PIDGains), got {self.base!r}")
        elif self.model is None:
            raise ParameterError(f"a {self.kind!r} Designer needs model= the design model (StageParams or Stage)")

    def __call__(self, **point):
        if self.kind == "gains":
            try:
                gains = dataclasses.replace(self.base, **point)
            except TypeError as exc:
                names = [f.name for f in dataclasses.fields(self.base)]
                raise ParameterError(f"grid names {sorted(point)} but {type(self.base).__name__} has the fields "
                                     f"{names}") from exc
            return controller_from_gains(gains)
        fn = family(self.kind).design_function()
        try:
            gains = fn(self.model, fs=self.fs, **{**self.fixed, **point})
        except TypeError as exc:
            raise ParameterError(f"{fn.__name__} does not take {sorted(point)} (with fixed {sorted(self.fixed)}): "
                                 f"{exc}") from exc
        return controller_from_gains(gains)
