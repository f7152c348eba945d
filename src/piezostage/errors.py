"""Exception hierarchy of piezostage.

Every error the package raises on purpose derives from :class:`PiezostageError`; each subclass also
derives from the matching built-in exception so that ``except ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = [
    "PiezostageError",
    "ParameterError",
    "DataError",
    "SimulationError",
    "DesignError",
    "IdentificationError",
    "ConfigError",
]


class PiezostageError(Exception):
    """Base class of every error raised by piezostage."""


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
