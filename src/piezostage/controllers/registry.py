"""One registered record per controller family; everything that lists controllers derives from it.

A *family* (AISMC, PID, SMC, SMC-PI, or a user's own) is one :class:`ControllerFamily`: its name (the
``kind`` of controller files, suite configs and the CLI), report label and colour, gain-set class,
controller class, compiled kernel, parameter and state :class:`~piezostage.controllers.layout.Layout`,
monitors and design function. Serialisation (``save_controller`` / ``load_controller``), design
(``piezostage design``, sweeps, the study runner), the suite config, the report and the C export
(``export_c`` translates the kernel's own Python source) look the family up here, so adding a
controller is one module (gains, controller, kernel, layouts, design function) plus one
:func:`register` call::

    from piezostage.controllers.registry import ControllerFamily, register
    register(ControllerFamily(name="my-pi", label="my PI", gains=MyGains, controller=MyController,
                              kernel=my_step, params=PARAMS, state=STATE, monitors=MONITORS,
                              design=design_my_pi))

The built-in families are registered in :mod:`piezostage.controllers.families`. Their kernels are
also dispatched by an integer inside the fused simulation loop, which keeps that loop cached on disk
(:mod:`piezostage.controllers._dispatch`, generated from the built-in families by
``python -m piezostage.controllers._dispatch_gen``; a test fails when it is out of date). A family registered at run time runs
through the uncached twin of the loop: identical results, one compilation per process.

The gain-set class must be a frozen dataclass with ``fs`` [Hz], ``to_dict()`` (JSON-ready, SI) and
``from_dict(d)`` (the inverse; unknown keys are an error); the controller class a
:class:`~piezostage.controllers.base.KernelController` built as ``controller(gains)``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import inspect
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ParameterError
from .base import KernelController
from .layout import Layout

__all__ = ["ControllerFamily", "register", "unregister", "registered", "family", "families", "names",
           "builtin_names", "family_of", "builtin_kind", "FamilyView"]

_NAME = re.compile(r"[a-z][a-z0-9]*(?:-[a-z0-9]+)*\Z")


@dataclass(frozen=True, slots=True, kw_only=True)
class ControllerFamily:
    """Everything piezostage needs to know about one controller family."""

    name: str
    """kind id in controller files, suite configs and the CLI (lower case, digits, '-'), e.g. "aismc" """
    label: str
    """display name in reports, tables and legends, e.g. "AISMC (proposed)" """
    gains: type
    """gain-set class: frozen dataclass with ``fs`` [Hz], ``to_dict()`` and ``from_dict(d)``"""
    controller: type
    """controller class (a KernelController subclass), ``controller(gains)``"""
    kernel: object
    """compiled ``step(p, s, y, r, r_dot, r_ddot) -> u`` (a numba ``njit`` dispatcher)"""
    params: Layout
    """layout of the packed parameter vector"""
    state: Layout
    """layout of the state vector"""
    monitors: Mapping = field(default_factory=dict)
    """monitor name -> state index of the quantities worth recording (as ``KernelBundle.monitors``)"""
    design: Callable | str | None = None
    """``design(model, *, fs, ...) -> gains``, or "module:function" imported on first use (None: the
    family has no design rule; it is then built from gain sets only). The built-in families hold their
    rule design here; a design that runs the simulator is provided from above it
    (``piezostage.tuning.provide``; ``piezostage.tuning.family(name)`` is the record with it in place)"""
    color: str = "#7f7f7f"
    """colour of the family in every figure"""
    emphasis: bool = False
    """drawn on top of the others in figures (the proposed controller)"""
    aliases: Mapping = field(default_factory=dict)
    """generic design option -> this family's design keyword (PID: {"bandwidth": "crossover"})"""
    plant_inputs: Callable | None = None
    """``plant_inputs(plant, *, fs, span, seed) -> dict``: design keywords measured on the plant before the
    design, as on the bench (B3: the open-loop record its inverse operator is fitted to, provided by
    ``piezostage.tuning``); used by the study runner"""
    summary: Callable | None = None
    """``summary(gains, model=None) -> [(name, value, unit)]`` rows describing a design (CLI, files)"""
    c_notes: Callable | None = None
    """``c_notes(gains) -> [str]``: derived quantities worth a line in the exported C header"""
    description: str = ""
    """one line for help texts"""

    def __post_init__(self):
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ParameterError(f"family name must be lower-case letters and digits, words joined by '-' (e.g. "
                                 f"'smc-pi'), got {self.name!r}")
        if not isinstance(self.label, str) or not self.label.strip():
            raise ParameterError(f"family {self.name!r}: label must be a non-empty string, got {self.label!r}")
        g = self.gains
        if not (isinstance(g, type) and dataclasses.is_dataclass(g) and callable(getattr(g, "from_dict", None))
                and callable(getattr(g, "to_dict", None))):
            raise ParameterError(f"family {self.name!r}: gains must be a dataclass with to_dict() and from_dict(), "
                                 f"got {g!r}")
        if not (isinstance(self.controller, type) and issubclass(self.controller, KernelController)):
            raise ParameterError(f"family {self.name!r}: controller must be a KernelController subclass, got "
                                 f"{self.controller!r}")
        if not callable(getattr(self.kernel, "py_func", None)):
            raise ParameterError(f"family {self.name!r}: kernel must be a numba.njit function "
                                 f"step(p, s, y, r, r_dot, r_ddot) -> u, got {self.kernel!r}")
        for what in ("params", "state"):
            if not isinstance(getattr(self, what), Layout):
                raise ParameterError(f"family {self.name!r}: {what} must be a Layout, got {getattr(self, what)!r}")
        mons = dict(self.monitors)
        for k, v in mons.items():
            if not isinstance(k, str) or not isinstance(v, int) or not 0 <= v < self.state.size:
                raise ParameterError(f"family {self.name!r}: monitors must map names to state indices, got {k!r}: {v!r}")
        object.__setattr__(self, "monitors", mons)
        object.__setattr__(self, "aliases", dict(self.aliases))
        if self.design is not None and not (callable(self.design) or (isinstance(self.design, str)
                                                                      and ":" in self.design)):
            raise ParameterError(f"family {self.name!r}: design must be a function or 'module:function', got "
                                 f"{self.design!r}")

    # -- design ----------------------------------------------------------------------------------
    def design_function(self) -> Callable:
        """the design function (imported now when given as 'module:function')"""
        d = self.design
        if d is None:
            raise ParameterError(f"controller family {self.name!r} has no design function; build it from a gain set")
        if isinstance(d, str):
            mod, _, attr = d.partition(":")
            d = getattr(importlib.import_module(mod), attr)
        return d

    def design_options(self) -> tuple[str, ...]:
        """the keyword options of the design function (after ``model`` and ``fs``), in the aliases' generic
        names where the family has one"""
        sig = inspect.signature(self.design_function())
        back = {v: k for k, v in self.aliases.items()}
        return tuple(back.get(n, n) for n, p in sig.parameters.items()
                     if p.kind is inspect.Parameter.KEYWORD_ONLY and n != "fs")

    def accepts(self, option: str) -> bool:
        """True when the design function takes the (generic) option ``option``"""
        return option in self.design_options()

    def design_gains(self, model, *, fs: float, **options):
        """``design(model, fs=fs, **options)``: options in generic names (``aliases`` applied); an option
        the design function does not take is a ParameterError naming the ones it takes"""
        fn = self.design_function()
        known = self.design_options()
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ParameterError(f"{getattr(fn, '__name__', self.name)} (controller {self.name!r}) does not take "
                                 f"{unknown}; it takes {list(known)}")
        return fn(model, fs=fs, **{self.aliases.get(k, k): v for k, v in options.items()})

    # -- gains <-> controller / dict ---------------------------------------------------------------
    def make(self, gains) -> KernelController:
        """the controller of a gain set

        ``gains``: a gain set of this family.
        """
        return self.controller(gains)

    def gains_to_dict(self, gains) -> dict:
        """JSON-ready dict of a gain set (without a "kind" key)

        ``gains``: a gain set of this family.
        """
        d = dict(gains.to_dict())
        d.pop("kind", None)
        return d

    def gains_from_dict(self, d: dict):
        """the gain set of the dict ``d`` that :meth:`gains_to_dict` wrote"""
        return self.gains.from_dict(d)

    @property
    def builtin(self) -> bool:
        """True when the kernel is dispatched by kind inside the cached simulation loop"""
        return builtin_kind(self.kernel) >= 0


# ------------------------------------------------------------------------------------------------
# the registry
# ------------------------------------------------------------------------------------------------
_FAMILIES: dict[str, ControllerFamily] = {}
_BUILTINS = {"loaded": False}


def _loaded() -> dict:
    """the registry, with the built-in families registered (imported on first use)"""
    if not _BUILTINS["loaded"]:
        _BUILTINS["loaded"] = True  # first: families.py itself calls register()
        from . import families  # noqa: F401
    return _FAMILIES


def register(fam: ControllerFamily, *, replace: bool = False) -> ControllerFamily:
    """Register a controller family (see the module docstring); returns it.

    A name or a gain-set class that is already registered is an error unless ``replace=True``. The
    controller class's ``kind`` is set to the family name.

    ``fam``: the :class:`ControllerFamily`.
    """
    if not isinstance(fam, ControllerFamily):
        raise ParameterError(f"register needs a ControllerFamily, got {type(fam).__name__}")
    fams = _loaded()
    old = fams.get(fam.name)
    if old is not None and not replace:
        raise ParameterError(f"controller family {fam.name!r} is already registered (pass replace=True to replace it)")
    for other in fams.values():
        if other.name != fam.name and (other.gains is fam.gains or other.controller is fam.controller):
            raise ParameterError(f"family {fam.name!r}: its gains or controller class already belongs to family "
                                 f"{other.name!r}")
    own = fam.controller.__dict__.get("kind")
    if own is not None and own != fam.name:
        raise ParameterError(f"family {fam.name!r}: {fam.controller.__name__}.kind is {own!r}; leave it to the registry")
    fam.controller.kind = fam.name
    fams[fam.name] = fam
    return fam


def unregister(name: str) -> None:
    """remove a family registered at run time (the built-in families stay)"""
    fam = _loaded().get(name)
    if fam is None:
        return
    if name in builtin_names():
        raise ParameterError(f"controller family {name!r} is built in and cannot be removed")
    del _FAMILIES[name]
    if fam.controller.__dict__.get("kind") == name:
        del fam.controller.kind


@contextlib.contextmanager
def registered(fam: ControllerFamily):
    """``with registered(family): ...``: the family is registered inside the block only (tests, scripts)"""
    register(fam)
    try:
        yield fam
    finally:
        unregister(fam.name)


def families() -> tuple[ControllerFamily, ...]:
    """every registered family, built-in ones first, in registration order"""
    return tuple(_loaded().values())


def builtin_names() -> tuple[str, ...]:
    """the names of the built-in families (registered by :mod:`piezostage.controllers.families`)"""
    _loaded()
    from .families import BUILTIN

    return tuple(f.name for f in BUILTIN)


def names() -> tuple[str, ...]:
    """the names of every registered family"""
    return tuple(_loaded())


def family(name: str) -> ControllerFamily:
    """the family called ``name``; a ParameterError lists the known ones"""
    fams = _loaded()
    if isinstance(name, str) and name in fams:
        return fams[name]
    raise ParameterError(f"unknown controller {name!r}; known controllers: {', '.join(fams)}")


def family_of(obj) -> ControllerFamily | None:
    """the family of a gain set, a controller, or either class; None when not registered

    ``obj``: a gain set, controller or class.
    """
    cls = obj if isinstance(obj, type) else type(obj)
    for fam in _loaded().values():
        if cls is fam.gains or cls is fam.controller:
            return fam
    gains = getattr(obj, "gains", None)
    if gains is not None and not isinstance(obj, type):
        return family_of(gains)
    return None


class FamilyView(Mapping):
    """a live read-only mapping name -> ``getattr(family, attr)`` over the registered families,
    optionally with fixed extra entries (e.g. the colours of "reference" and "measured")"""

    def __init__(self, attr: str, extra: Mapping | None = None):
        self._attr = attr
        self._extra = dict(extra or {})

    def _items(self) -> dict:
        out = {f.name: getattr(f, self._attr) for f in families()}
        for k, v in self._extra.items():
            out.setdefault(k, v)
        return out

    def __getitem__(self, key):
        return self._items()[key]

    def __iter__(self):
        return iter(self._items())

    def __len__(self):
        return len(self._items())

    def __repr__(self):
        return f"FamilyView({self._attr!r}: {self._items()!r})"


# ------------------------------------------------------------------------------------------------
# the integer dispatch of the built-in kernels (generated module _dispatch.py)
# ------------------------------------------------------------------------------------------------
def builtin_kind(step) -> int:
    """the integer kind of a built-in kernel inside the cached loop, or -1"""
    from ._dispatch import BUILTIN_KINDS

    return BUILTIN_KINDS.get(step, -1)
