"""Controller files: ``save_controller(controller_or_gains, path)`` and ``load_controller(path)``.

A controller file is JSON, written atomically, and holds everything needed to rebuild the controller
bit for bit::

    {
      "format": "piezostage-controller", "format_version": 1,
      "piezostage_version": "0.1.0", "kind": "aismc" | "pid" | "smc" | "smc-pi",
      "fs": 20000.0,
      "gains": {... every gain field, SI units ...},
      "units": {field: unit, ...},
      "model": {... the nominal StageParams.to_dict() ...},    (null for a PID without feedforward)
      "model_units": {parameter: unit, ...},
      "meta": {... free design notes (optional) ...}
    }

Supported kinds: :class:`~piezostage.controllers.aismc.AISMC`, :class:`~piezostage.controllers.pid.PID`,
:class:`~piezostage.controllers.smc.SMC` (B2) and :class:`~piezostage.controllers.smc.SMCPI` (B3).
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

from ..errors import DataError, ParameterError
from ..models.params import PARAM_UNITS, StageParams
from .aismc import AISMC, AISMCGains
from .pid import PID, PIDGains
from .smc import SMC, SMCPI, SMCGains, SMCPIGains

__all__ = ["save_controller", "load_controller", "load_gains", "controller_from_gains", "gains_to_dict",
           "FORMAT", "FORMAT_VERSION", "KINDS"]

FORMAT = "piezostage-controller"
FORMAT_VERSION = 1

#: kind -> (gains class, controller class)
KINDS = {"aismc": (AISMCGains, AISMC), "pid": (PIDGains, PID), "smc": (SMCGains, SMC), "smc-pi": (SMCPIGains, SMCPI)}
_KIND_OF = {g: k for k, (g, _) in KINDS.items()}


@functools.lru_cache(maxsize=None)
def field_units(cls) -> dict:
    """unit of every dataclass field of ``cls``, read from the first ``[unit]`` of the field's
    docstring (``"-"`` when it names none)"""
    out = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):  # pragma: no cover - source not available
            continue
        body = tree.body[0].body
        for a, b in zip(body, body[1:]):
            if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and isinstance(b, ast.Expr) \
                    and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str):
                units = [u for u in re.findall(r"\[([^\[\]]+)\]", b.value.value) if not re.fullmatch(r"[-\d\s.,]+", u)]
                out[a.target.id] = units[0] if units else "-"
    return out


def gains_to_dict(gains) -> dict:
    """JSON-ready dict of a gain set (the nominal model as :meth:`StageParams.to_dict`)"""
    if isinstance(gains, PIDGains):
        d = {f.name: getattr(gains, f.name) for f in dataclasses.fields(gains)}
        d["feedforward"] = None if gains.feedforward is None else gains.feedforward.to_dict()
        return d
    if isinstance(gains, (AISMCGains, SMCGains, SMCPIGains)):
        d = dict(gains.to_dict())
        d.pop("kind", None)
        return d
    raise ParameterError(f"not a piezostage gain set: {type(gains).__name__}")


def _pid_from_dict(d: dict) -> PIDGains:
    d = dict(d)
    names = {f.name for f in dataclasses.fields(PIDGains)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ParameterError(f"unknown PID gain field(s) {unknown}; expected some of {sorted(names)}")
    ff = d.get("feedforward")
    if ff is not None:
        d["feedforward"] = StageParams.from_dict(ff)
    return PIDGains(**d)


def _gains_from_dict(kind: str, d: dict):
    if kind == "pid":
        return _pid_from_dict(d)
    return KINDS[kind][0].from_dict(d)


def _nominal_model(gains) -> StageParams | None:
    if isinstance(gains, PIDGains):
        return gains.feedforward
    if isinstance(gains, SMCPIGains):
        return gains.smc.model
    return gains.model


def _units(gains) -> dict:
    u = dict(field_units(type(gains)))
    if isinstance(gains, SMCPIGains):
        u.pop("smc", None)
        u.update({f"smc.{k}": v for k, v in field_units(SMCGains).items() if k != "model"})
    u.pop("model", None)
    u.pop("feedforward", None)
    return u


def save_controller(controller_or_gains, path, *, meta: dict | None = None) -> Path:
    """Write a controller (or its gain set) to ``path`` as JSON (atomically); returns the path.

    ``meta`` is an optional JSON-ready dict of design notes stored alongside (e.g. the design summary).
    """
    from .. import __version__
    from ..io import write_json

    obj = controller_or_gains
    gains = getattr(obj, "gains", obj)
    kind = _KIND_OF.get(type(gains))
    if kind is None:
        raise ParameterError(f"save_controller needs an AISMC, PID, SMC or SMCPI controller or gain set, got "
                             f"{type(obj).__name__}")
    if meta is not None and not isinstance(meta, dict):
        raise ParameterError(f"meta must be a dict or None, got {type(meta).__name__}")
    model = _nominal_model(gains)
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "piezostage_version": __version__,
        "kind": kind,
        "fs": float(gains.fs),
        "gains": gains_to_dict(gains),
        "units": _units(gains),
        "model": None if model is None else model.to_dict(),
        "model_units": dict(PARAM_UNITS),
        "meta": {} if meta is None else meta,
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
    """the gain set stored in a controller file (AISMCGains, PIDGains, SMCGains or SMCPIGains)"""
    doc = _read(path)
    p = str(path)
    for key in ("kind", "gains", "fs"):
        if key not in doc:
            raise DataError(f"controller file {p!r} has no {key!r} field")
    kind = doc["kind"]
    if kind not in KINDS:
        raise DataError(f"controller file {p!r} has unknown kind {kind!r}; known: {', '.join(KINDS)}")
    version = doc.get("format_version", FORMAT_VERSION)
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise DataError(f"controller file {p!r} has format_version {version!r}; this piezostage reads <= {FORMAT_VERSION}")
    if not isinstance(doc["gains"], dict):
        raise DataError(f"controller file {p!r}: 'gains' must be an object")
    try:
        gains = _gains_from_dict(kind, doc["gains"])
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
    kind = _KIND_OF.get(type(gains))
    if kind is None:
        raise ParameterError(f"not a piezostage gain set: {type(gains).__name__}")
    return KINDS[kind][1](gains)


def load_controller(path):
    """Rebuild the controller stored by :func:`save_controller` (or ``piezostage design``).

    Returns an :class:`AISMC`, :class:`PID`, :class:`SMC` or :class:`SMCPI` with ``dt``, ``reset()``
    and ``step(y, r, r_dot=None, r_ddot=None) -> u``. Raises :class:`DataError` for a missing,
    unreadable or corrupt file, an unknown kind or missing/invalid fields.
    """
    return controller_from_gains(load_gains(path))
