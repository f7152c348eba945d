"""The registry of identification families: name -> estimator class.

A family module registers its estimator class with :func:`register` when it is imported (the
package ``__init__`` imports every built-in family); :class:`~.model.IdentifiedModel` finds the
family-specific parts (simulation, JSON, invariants) through :func:`family_class`. This module
imports nothing of the package, so no family import can form a cycle through it.
"""

from __future__ import annotations

from ..errors import ParameterError

__all__ = ["FAMILIES", "register", "family_class"]

#: the built-in families, in the order the CLI and the documentation list them
FAMILIES = ("hfm", "bouc-wen", "prandtl-ishlinskii", "linear")

_REGISTRY: dict[str, type] = {}


def register(cls):
    """class decorator: register an estimator class under its ``family`` name"""
    _REGISTRY[cls.family] = cls
    return cls


def family_class(family: str):
    """the estimator class registered for ``family``"""
    if family not in _REGISTRY:
        raise ParameterError(f"unknown model family {family!r}; known: {', '.join(_REGISTRY) or ', '.join(FAMILIES)}")
    return _REGISTRY[family]


def registered() -> dict[str, type]:
    """a copy of the registry (family -> estimator class)"""
    return dict(_REGISTRY)
