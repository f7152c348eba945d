"""Atomic file writing: every result lands complete or not at all (temporary file, then rename)."""

from __future__ import annotations

import ctypes
import errno
import io
import json
import os
import stat
import sys
import tempfile
from pathlib import Path

import numpy as np

from .errors import DataError

__all__ = ["atomic_write_bytes", "atomic_write_text", "write_json", "write_csv", "write_npz", "ensure_dir"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()


def ensure_dir(path) -> Path:
    """create directory ``path`` (and parents) if needed and check that it is writable"""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise DataError(f"output path {str(p)!r} exists and is not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"cannot create output folder {str(p)!r}: {exc.strerror or exc}") from exc
    if not p.is_dir():
        raise DataError(f"output path {str(p)!r} exists and is not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise DataError(f"output folder {str(p)!r} is not writable")
    return p


def _load_renameat2():
    """libc's renameat2 (Linux, glibc >= 2.28), or None"""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _load_renameat2()
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
#: errno values of renameat2 that mean "this file system or kernel cannot exchange": use os.replace
_NO_EXCHANGE = {errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.ENOENT, errno.EPERM}


def _swap_into_place(tmp: str, path: Path) -> None:
    """move the complete temporary file ``tmp`` to ``path`` atomically.

    Where ``path`` is an existing regular file and the kernel can (Linux >= 3.15, ext4, xfs, btrfs,
    tmpfs), the two names are exchanged in one step (``renameat2(RENAME_EXCHANGE)``) and the old
    contents, now under the temporary name, are unlinked. Readers see the old file or the new one,
    never a partial one or none, exactly as with ``os.replace``; the difference is that ext4 does not
    force an immediate write-back of the new data, which ``os.replace`` over an existing file triggers
    (``auto_da_alloc``; ~0.2-0.5 ms per file here, the largest fixed cost of a short CLI run).
    Everywhere else: ``os.replace``.
    """
    if _RENAMEAT2 is not None:
        try:
            st = os.lstat(path)
        except OSError:
            st = None
        if st is not None and stat.S_ISREG(st.st_mode):
            if _RENAMEAT2(_AT_FDCWD, os.fsencode(tmp), _AT_FDCWD, os.fsencode(path), _RENAME_EXCHANGE) == 0:
                os.unlink(tmp)  # the old contents; if interrupted here, only a hidden .tmp file is left
                return
            err = ctypes.get_errno()
            if err not in _NO_EXCHANGE:
                raise OSError(err, os.strerror(err), str(path))
    os.replace(tmp, path)


def atomic_write_bytes(path, data: bytes) -> Path:
    """write ``data`` to ``path`` via a temporary file in the same folder and an atomic rename.

    Atomic against interruption: ``path`` holds the old contents or the complete new ones, never a
    partial file. No fsync: durability against a power cut is left to the file system (an fsync per
    file would dominate short CLI runs)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise DataError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            os.fchmod(fh.fileno(), _FILE_MODE)  # mkstemp creates 0600; results are ordinary files
        _swap_into_place(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """write ``text`` to ``path`` atomically (a temporary file, then a rename)"""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path, obj) -> Path:
    """atomic JSON write; non-finite floats are refused (JSON has no NaN)

    ``path``: the file; ``obj``: a JSON-ready object.
    """
    try:
        text = json.dumps(obj, indent=2, allow_nan=False, default=_json_default)
    except ValueError as exc:
        raise DataError(f"refusing to write non-finite numbers to {str(path)!r}: {exc}") from exc
    return atomic_write_text(path, text + "\n")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_csv(path, columns: dict[str, np.ndarray], *, fmt: str = "%.10g") -> Path:
    """atomic CSV write: header line of column names, then one row per sample, no comment lines

    ``path``: the file; ``columns``: name -> 1-D array (one length); ``fmt``: the number format.
    """
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    if not np.all(np.isfinite(data)):
        raise DataError(f"refusing to write non-finite values to {str(path)!r}")
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(names), comments="", fmt=fmt)
    return atomic_write_text(path, buf.getvalue())


def write_npz(path, arrays: dict[str, np.ndarray]) -> Path:
    """atomic NPZ write of named arrays

    ``path``: the file; ``arrays``: name -> array.
    """
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return atomic_write_bytes(path, buf.getvalue())
