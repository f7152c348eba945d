"""Boundary validation helpers: every message names the argument, the rule and what was received."""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from .errors import ParameterError


def plain(value) -> str:
    """``value`` as a person reads it in a message: a number as a plain number (``nan``, ``0.25``,
    ``3``; never ``np.float64(nan)``), a sequence of numbers as ``[1, 2.5]``, anything else as its repr"""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return plain(value.item())
    if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.size <= 8):
        items = value.tolist() if isinstance(value, np.ndarray) else value
        text = ", ".join(plain(v) for v in items)
        return f"({text})" if isinstance(value, tuple) else f"[{text}]"
    return repr(value)


def _describe(value) -> str:
    if isinstance(value, np.ndarray) and value.ndim > 0:
        return f"array of shape {value.shape} and dtype {value.dtype}"
    return f"{plain(value)} ({type(value).__name__})"


def real(name: str, value, *, positive: bool = False, nonnegative: bool = False,
         low: float | None = None, high: float | None = None, error: type = ParameterError) -> float:
    """Return ``value`` as a finite float, or raise ``error`` (default :class:`ParameterError`)
    naming ``name``, the rule and the value received."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise error(f"{name} must be a number, got {_describe(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise error(f"{name} must be finite, got {v!r}")
    if positive and not v > 0:
        raise error(f"{name} must be > 0, got {v:g}")
    if nonnegative and not v >= 0:
        raise error(f"{name} must be >= 0, got {v:g}")
    if low is not None and v < low:
        raise error(f"{name} must be >= {low:g}, got {v:g}")
    if high is not None and v > high:
        raise error(f"{name} must be <= {high:g}, got {v:g}")
    return v


def integer(name: str, value, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int, or raise :class:`ParameterError` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterError(f"{name} must be an integer, got {_describe(value)}")
    v = int(value)
    if low is not None and v < low:
        raise ParameterError(f"{name} must be >= {low}, got {v}")
    if high is not None and v > high:
        raise ParameterError(f"{name} must be <= {high}, got {v}")
    return v


def choice(name: str, value, options) -> str:
    """Return ``value`` if it is one of ``options``."""
    if value not in options:
        raise ParameterError(f"{name} must be one of {', '.join(map(str, options))}; got {value!r}")
    return value


def finite_array(name: str, value, *, ndim: int | None = None) -> np.ndarray:
    """Return ``value`` as a float64 array with only finite entries."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be numeric, got {_describe(value)}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ParameterError(f"{name} must be {ndim}-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr.ravel()))[0])
        raise ParameterError(f"{name} must be finite; entry {bad} is {plain(arr.ravel()[bad])}")
    return arr


def dataclass_kwargs(cls, d, what: str) -> dict:
    """the keyword arguments of the dataclass ``cls`` in the dict ``d`` (a file's object named ``what``): a
    ParameterError names a value that is not an object and every unknown key"""
    if not isinstance(d, dict):
        raise ParameterError(f"{what} must be an object, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ParameterError(f"unknown {what} field(s) {unknown}; expected some of {sorted(names)}")
    return dict(d)
