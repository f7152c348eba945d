"""Exception hierarchy of piezostage.

Every error the package raises on purpose derives from :class:`PiezostageError`; each subclass also
derives from the matching built-in exception so that ``except ValueError`` keeps working.
"""

from __future__ import annotations

import re

__all__ = [
    "PiezostageError",
    "ParameterError",
    "DataError",
    "SimulationError",
    "DesignError",
    "IdentificationError",
    "ConfigError",
    "IdentificationWarning",
]


#: a NumPy scalar's repr inside a message (NumPy >= 2: ``np.float64(nan)``), read as the plain number
_NUMPY_REPR = re.compile(r"\bnp\.(?:float|int|uint|complex|longdouble|bool)\w*\(([^()]*)\)")


def plain_text(message: str) -> str:
    """``message`` with every NumPy scalar repr (``np.float64(0.5)``) replaced by its plain number"""
    return _NUMPY_REPR.sub(r"\1", message)


class PiezostageError(Exception):
    """Base class of every error raised by piezostage. A message reads numbers plainly: a NumPy
    scalar's repr (``np.float64(nan)``) is shown as the number (``nan``)."""

    def __init__(self, *args):
        if args and isinstance(args[0], str):
            args = (plain_text(args[0]),) + args[1:]
        super().__init__(*args)


class ParameterError(PiezostageError, ValueError):
    """A parameter or argument is out of its domain (wrong type, sign, range, shape or non-finite)."""


class DataError(PiezostageError, ValueError):
    """A data file or record is missing, unreadable or malformed."""


class SimulationError(PiezostageError, RuntimeError):
    """A compiled simulation loop reported a failure (non-finite state, divergence)."""


class DesignError(PiezostageError, ValueError):
    """A controller design violates a stability or sampling rule."""


class IdentificationError(PiezostageError, RuntimeError):
    """Model identification failed to produce a usable model."""


class ConfigError(PiezostageError, ValueError):
    """An experiment configuration is invalid (unknown key, bad value)."""


class IdentificationWarning(UserWarning):
    """An identified model is usable for prediction but part of it is not determined by the record
    (e.g. a resonance far above the excitation's band); the model's provenance says which part."""
