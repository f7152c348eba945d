"""The environment of a subprocess that must run the same piezostage as the test process.

Whether the package is installed (``pip install .``, a copy in site-packages), installed editable,
or taken from ``src/`` through PYTHONPATH, the subprocess imports the very files this process
imported, and so shares their compiled-kernel cache (a subprocess importing another copy would
compile every kernel again: minutes on a loaded machine).
"""

from __future__ import annotations

import os
from pathlib import Path

import piezostage

#: the folder that holds the imported ``piezostage`` package (``src/`` or ``site-packages/``)
PACKAGE_ROOT = Path(piezostage.__file__).resolve().parents[1]


def python_env(base: dict | None = None, **extra: str) -> dict:
    """``base`` (default ``os.environ``) with PYTHONPATH led by the imported package's folder, plus ``extra``"""
    env = dict(os.environ if base is None else base)
    rest = env.get("PYTHONPATH", "")
    env["PYTHONPATH"] = os.pathsep.join([str(PACKAGE_ROOT)] + ([rest] if rest else []))
    env.update(extra)
    return env
