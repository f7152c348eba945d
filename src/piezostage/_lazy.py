"""A package's curated public API, imported on first use (PEP 562).

A package ``__init__`` states its public names and the module that defines each::

    __getattr__, __dir__, __all__ = attach(__name__, {".params": ("StageParams",), ".twin": ("Stage",)})

``pkg.StageParams`` imports ``pkg.params`` when it is first touched (then it is a plain attribute),
``dir(pkg)`` and ``from pkg import *`` see every public name, and ``pkg.sub`` imports any
sub-module on first use. So ``import piezostage`` and the CLI's ``--help`` load no numba, scipy or
matplotlib until a name that needs them is used.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

__all__ = ["attach"]


def attach(package: str, exports: dict[str, tuple[str, ...]], *, submodules: tuple[str, ...] = ()):
    """``(__getattr__, __dir__, __all__)`` of the package ``package`` whose public names ``exports`` maps
    from the (relative, ``".module"``) module that defines them, in the order of ``__all__``;
    ``submodules``: the sub-modules that ``dir()`` lists too (every sub-module loads on first use)"""
    home: dict[str, str] = {}
    for module, names in exports.items():
        for name in names:
            if name in home:
                raise ValueError(f"{package}: {name!r} is exported from both {home[name]} and {module}")
            home[name] = module

    def __getattr__(name: str):
        module = home.get(name)
        if module is not None:
            value = getattr(importlib.import_module(module, package), name)
            setattr(sys.modules[package], name, value)  # the next look-up is a plain attribute
            return value
        if not name.startswith("__") and importlib.util.find_spec(f"{package}.{name}") is not None:
            return importlib.import_module(f"{package}.{name}")  # a sub-module: pkg.deploy, pkg.models.twin
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(home) | set(submodules))

    return __getattr__, __dir__, list(home)
