"""Keep numba's on-disk cache of the package's compiled kernels consistent with their sources.

Numba keys a cached function on the time stamp of *its own* source file. It does not notice a change
in another module whose kernels it inlines or calls (the fused loop inlines the controller and plant
kernels, the identification kernels the plant right-hand side, the AISMC kernel the observers), nor
in module-level constants it froze at compile time (the parameter layout of ``models.params``). A
stale entry would silently run the old code. So a digest of every module that holds kernels or their
constants is kept next to the cache, and all cached kernels of the package are dropped when it
changes (a developer's edit; an upgrade changes every time stamp anyway). The check costs about a
millisecond at import; a change costs one recompilation.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["drop_stale_kernel_caches"]

#: sub-packages whose modules define compiled kernels or the constants frozen into them
KERNEL_PACKAGES = ("models", "controllers", "observers", "identification", "simulation", "signals")
#: modules outside those sub-packages that hold cached kernels (which inline the packages' kernels)
KERNEL_MODULES = ("deploy/twin.py",)
_STAMP = "kernel-sources.sha256"


def _digest(root: Path) -> str:
    h = hashlib.sha256()
    files = [p for d in KERNEL_PACKAGES for p in (root / d).rglob("*.py")] + [root / m for m in KERNEL_MODULES]
    for f in sorted(files):
        h.update(str(f.relative_to(root)).encode())
        try:
            h.update(f.read_bytes())
        except OSError:
            pass
    return h.hexdigest()


def drop_stale_kernel_caches(root: Path | None = None) -> bool:
    """drop the package's numba cache files when a kernel source changed; True when it dropped them"""
    root = Path(__file__).resolve().parent if root is None else root
    digest = _digest(root)
    stamp = root / "__pycache__" / _STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        cached = [f for d in KERNEL_PACKAGES for f in (root / d).rglob("__pycache__/*.nb[ic]")]
        for m in KERNEL_MODULES:
            mod = root / m
            cached += list((mod.parent / "__pycache__").glob(f"{mod.stem}.*.nb[ic]"))
        for f in cached:
            try:
                f.unlink()
            except FileNotFoundError:  # another process got there first
                pass
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_suffix(f".{id(digest)}.tmp")
        tmp.write_text(digest)
        tmp.replace(stamp)
    except OSError:  # read-only install: numba then caches elsewhere (or not at all)
        return False
    return True
