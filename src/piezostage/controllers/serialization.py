"""Controller files: ``save_controller(controller_or_gains, path)`` and ``load_controller(path)``.

A controller file is JSON, written atomically, and holds everything needed to rebuild the controller
bit for bit::

    {
      "format": "piezostage-controller", "format_version": 1,
      "piezostage_version": "0.1.0", "kind": "aismc" | "pid" | "smc" | "smc-pi" | ...,
      "fs": 20000.0,
      "gains": {... every gain field, SI units ...},
      "units": {field: unit, ...},
      "model": {... the nominal StageParams.to_dict() ...},    (null for a PID without feedforward)
      "model_units": {parameter: unit, ...},
      "meta": {... free design notes (optional) ...},
      "supervisor": {... Supervisor.to_dict(): bounds [m, V, s], safe action ...},
      "repetitive": {... RepetitiveParams.to_dict(): period [s], gain, cutoff [Hz], lead ...} | null
    }

The ``supervisor`` entry (:mod:`piezostage.controllers.supervisor`) is the controller's supervisor (the
default one derived from the design when a gain set is saved; ``{"enabled": false, ...}`` when it is
switched off); a file without it (older files) loads with the default supervisor. The ``repetitive``
entry (:mod:`piezostage.controllers.repetitive`) is the controller's repetitive stage (null or absent: off).

Supported kinds: every registered controller family (:mod:`piezostage.controllers.registry`): the
built-in AISMC, PID (B1), SMC (B2) and SMC-PI (B3), and any family registered at run time.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import json
import math
import re
import textwrap
from pathlib import Path

from collections.abc import Mapping

from ..errors import DataError, ParameterError
from ..models.params import PARAM_UNITS, StageParams
from . import registry
from .repetitive import RepetitiveParams
from .supervisor import Supervisor

__all__ = ["save_controller", "load_controller", "load_gains", "controller_from_gains", "gains_to_dict",
           "FORMAT", "FORMAT_VERSION", "KINDS"]

FORMAT = "piezostage-controller"
FORMAT_VERSION = 1


class _Kinds(Mapping):
    """kind -> (gains class, controller class) of every registered family (a live view of the registry)"""

    def __getitem__(self, kind):
        fam = registry.family(kind) if kind in registry.names() else None
        if fam is None:
            raise KeyError(kind)
        return fam.gains, fam.controller

    def __iter__(self):
        return iter(registry.names())

    def __len__(self):
        return len(registry.names())


#: kind -> (gains class, controller class), live over the registered families
KINDS = _Kinds()


def _family(gains, what: str):
    fam = registry.family_of(type(gains))
    if fam is None or type(gains) is not fam.gains:
        raise ParameterError(f"{what} needs a gain set or controller of a registered family "
                             f"({', '.join(registry.names())}), got {type(gains).__name__}")
    return fam


@functools.lru_cache(maxsize=None)
def field_docs(cls) -> dict:
    """the docstring of every dataclass field of ``cls`` (the string literal after the field), "" when it
    has none"""
    out = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):  # pragma: no cover - source not available
            continue
        body = tree.body[0].body
        for a, b in zip(body, body[1:] + [None]):
            if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name):
                doc = b.value.value if (isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                                        and isinstance(b.value.value, str)) else ""
                out[a.target.id] = " ".join(doc.split())
    return out


@functools.lru_cache(maxsize=None)
def field_units(cls) -> dict:
    """unit of every dataclass field of ``cls``, read from the first ``[unit]`` of the field's
    docstring (``"-"`` when it names none; fields without a docstring are left out)"""
    out = {}
    for name, doc in field_docs(cls).items():
        if not doc:
            continue
        units = [u for u in re.findall(r"\[([^\[\]]+)\]", doc) if not re.fullmatch(r"[-\d\s.,]+", u)]
        out[name] = units[0] if units else "-"
    return out


def gains_to_dict(gains) -> dict:
    """JSON-ready dict of a gain set (the nominal model as :meth:`StageParams.to_dict`)"""
    return _family(gains, "gains_to_dict").gains_to_dict(gains)


def _nominal_model(gains) -> StageParams | None:
    """the first StageParams field of a gain set, searched depth-first through nested gain sets"""
    for f in dataclasses.fields(gains):
        v = getattr(gains, f.name)
        if isinstance(v, StageParams):
            return v
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            m = _nominal_model(v)
            if m is not None:
                return m
    return None


def _units(gains, prefix: str = "") -> dict:
    """unit of every field, nested gain sets as 'field.sub'; nominal-model fields are left to model_units"""
    out = {}
    annotations = {f.name: str(f.type) for f in dataclasses.fields(gains)}
    for name, unit in field_units(type(gains)).items():
        v = getattr(gains, name)
        if isinstance(v, StageParams) or "StageParams" in annotations.get(name, ""):
            continue
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            out.update(_units(v, f"{prefix}{name}."))
        else:
            out[prefix + name] = unit
    return out


def save_controller(controller_or_gains, path, *, meta: dict | None = None) -> Path:
    """Write a controller (or its gain set) to ``path`` as JSON (atomically); returns the path.

    ``meta`` is an optional JSON-ready dict of design notes stored alongside (e.g. the design summary).

    ``controller_or_gains``: a controller or its gain set.
    """
    from .. import __version__
    from ..io import write_json

    obj = controller_or_gains
    gains = getattr(obj, "gains", obj)
    fam = _family(gains, "save_controller")
    if meta is not None and not isinstance(meta, dict):
        raise ParameterError(f"meta must be a dict or None, got {type(meta).__name__}")
    model = _nominal_model(gains)
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "piezostage_version": __version__,
        "kind": fam.name,
        "fs": float(gains.fs),
        "gains": fam.gains_to_dict(gains),
        "units": _units(gains),
        "model": None if model is None else model.to_dict(),
        "model_units": dict(PARAM_UNITS),
        "meta": {} if meta is None else meta,
        "supervisor": (obj.supervisor if obj is not gains and hasattr(obj, "supervisor")
                       else Supervisor.default_for(gains)).to_dict(),
        "repetitive": (None if obj is gains or getattr(obj, "repetitive", None) is None
                       else obj.repetitive.to_dict()),
    }
    return write_json(path, doc)


def _read(path) -> dict:
    p = Path(path)
    if not p.exists():
        raise DataError(f"controller file {str(p)!r} does not exist")
    if p.is_dir():
        raise DataError(f"controller file {str(p)!r} is a folder")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read controller file {str(p)!r}: {exc}") from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(f"controller file {str(p)!r} is not valid JSON (line {exc.lineno}, column {exc.colno}: "
                        f"{exc.msg})") from exc
    if not isinstance(doc, dict):
        raise DataError(f"controller file {str(p)!r} must hold a JSON object, got {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise DataError(f"{str(p)!r} is not a piezostage controller file (format={doc.get('format')!r}, "
                        f"expected {FORMAT!r}); write one with 'piezostage design' or save_controller()")
    return doc


def load_gains(path):
    """the gain set stored in a controller file (AISMCGains, PIDGains, SMCGains, SMCPIGains or the gain
    set of another registered family)

    ``path``: the controller JSON file.
    """
    doc = _read(path)
    p = str(path)
    for key in ("kind", "gains", "fs"):
        if key not in doc:
            raise DataError(f"controller file {p!r} has no {key!r} field")
    kind = doc["kind"]
    if not isinstance(kind, str) or kind not in registry.names():
        raise DataError(f"controller file {p!r} has unknown kind {kind!r}; known: {', '.join(registry.names())}")
    version = doc.get("format_version", FORMAT_VERSION)
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise DataError(f"controller file {p!r} has format_version {version!r}; this piezostage reads <= {FORMAT_VERSION}")
    if not isinstance(doc["gains"], dict):
        raise DataError(f"controller file {p!r}: 'gains' must be an object")
    try:
        gains = registry.family(kind).gains_from_dict(doc["gains"])
    except (ParameterError, TypeError, ValueError) as exc:
        msg = str(exc)
        m = re.search(r"missing \d+ required keyword-only argument[s]?: (.*)", msg)
        if m:
            msg = f"missing field(s) {m.group(1)}"
        raise DataError(f"controller file {p!r} ({kind}): invalid gains: {msg}") from exc
    fs = doc["fs"]
    if not isinstance(fs, (int, float)) or not math.isclose(float(fs), gains.fs, rel_tol=1e-12):
        raise DataError(f"controller file {p!r}: fs={fs!r} disagrees with the gains' fs={gains.fs!r}")
    return gains


def controller_from_gains(gains):
    """the controller object for a gain set"""
    return _family(gains, "controller_from_gains").make(gains)


def load_controller(path):
    """Rebuild the controller stored by :func:`save_controller` (or ``piezostage design``).

    Returns the family's controller (:class:`AISMC`, :class:`PID`, :class:`SMC`, :class:`SMCPI`, ...) with ``dt``, ``reset()``
    and ``step(y, r, r_dot=None, r_ddot=None) -> u``. Raises :class:`DataError` for a missing,
    unreadable or corrupt file, an unknown kind or missing/invalid fields.

    ``path``: the controller JSON file.
    """
    ctrl = controller_from_gains(load_gains(path))
    doc = _read(path)
    # the stages around the family's kernel (absent: the default supervisor, no repetitive stage)
    for key, cls, what in (("supervisor", Supervisor, "supervisor"), ("repetitive", RepetitiveParams, "repetitive stage")):
        entry = doc.get(key)
        if entry is not None:
            try:
                setattr(ctrl, key, cls.from_dict(entry))
            except (ParameterError, TypeError) as exc:
                raise DataError(f"controller file {str(path)!r}: invalid {what}: {exc}") from exc
    return ctrl
