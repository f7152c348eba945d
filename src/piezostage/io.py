"""Atomic file writing: every result lands complete or not at all (temporary file, then rename);
one writer per output folder (:func:`folder_lock`)."""

from __future__ import annotations

import ctypes
import errno
import io
import json
import os
import stat
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .errors import DataError

__all__ = ["atomic_write_bytes", "atomic_write_text", "write_json", "write_csv", "write_npz", "ensure_dir",
           "folder_lock", "FolderBusyError"]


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
                try:
                    os.unlink(tmp)  # the old contents; if interrupted here, only a hidden .tmp file is left
                except FileNotFoundError:  # a folder_lock's clean-up took it first (it is not marked in use)
                    pass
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
            _mark_in_use(fh.fileno())  # a folder_lock taken meanwhile leaves this live temporary file alone
            fh.write(data)
            os.fchmod(fh.fileno(), _FILE_MODE)  # mkstemp creates 0600; results are ordinary files
            fh.flush()
            _swap_into_place(tmp, path)  # still open, still marked: renaming an open file is fine on POSIX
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


# ------------------------------------------------------------------------------------------------
# one writer per output folder
# ------------------------------------------------------------------------------------------------
LOCK_NAME = ".piezostage.lock"


class FolderBusyError(DataError):
    """another process holds the output folder (:func:`folder_lock`)"""


#: file descriptors of the folder locks this process holds (closed in a forked child: see below)
_HELD: dict[int, Path] = {}


def _close_held_in_child() -> None:
    # a forked child (a worker of a process pool) shares the parent's open lock; closing its copy
    # leaves the parent's lock in force and lets the lock go when the parent dies, whatever the
    # children do (a flock is released when the last descriptor of it is closed)
    for fd in list(_HELD):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_held_in_child)


def _mark_in_use(fd: int) -> None:
    """mark a temporary file as being written (a shared ``flock`` for as long as ``fd`` is open)"""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: no marker (nor a lock-time clean-up that needs one)
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:  # a file system without flock: the write goes on unmarked
        pass


def _abandoned(path: Path) -> bool:
    """True if no live process is writing ``path`` (nobody holds its in-use mark)"""
    try:
        import fcntl
    except ImportError:  # pragma: no cover
        return True
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False  # gone already, or not ours to judge
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def _temp_leftovers(folder: Path):
    """the hidden temporary files of interrupted atomic writes (``.NAME.XXXX.tmp``, write probes) that
    no live process is writing: a single-file write (``identify``'s MODEL.json, say) into a folder that
    another run locks meanwhile keeps its temporary file"""
    for pattern in (".*.tmp", ".write-probe.*"):
        for f in folder.glob(pattern):
            if _abandoned(f):
                yield f


@contextmanager
def folder_lock(folder, *, what: str = "output folder", subfolders=()):
    """hold ``folder`` (created if needed) for this process: a second process asking for the same
    folder meanwhile gets :class:`FolderBusyError` at once, naming the folder and the holder's pid,
    instead of writing a mix of two runs into it. The lock (``flock`` on ``folder/.piezostage.lock``)
    goes with the process: a killed run leaves no stale lock. Once held, the temporary files an
    interrupted run left behind (in ``folder`` and its ``subfolders``) are removed; a temporary file
    that a live process is still writing (marked in use by :func:`atomic_write_bytes`) is kept.

    ``what``: the kind of study, named in the error when the folder is held.
    """
    p = ensure_dir(folder)
    if p.resolve() in {q.resolve() for q in _HELD.values()}:  # already held by this process (nested use)
        yield p
        return
    lock_path = p / LOCK_NAME
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
    except OSError as exc:
        raise DataError(f"cannot lock {what} {str(p)!r}: {exc.strerror or exc}") from exc
    try:
        _lock(fd, p, what)
    except BaseException:
        os.close(fd)
        raise
    _HELD[fd] = p
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n".encode(), 0)
        for sub in (p, *(p / s for s in subfolders)):
            if sub.is_dir():
                for f in _temp_leftovers(sub):
                    try:
                        f.unlink()
                    except OSError:
                        pass
        yield p
    finally:
        _HELD.pop(fd, None)
        try:
            os.ftruncate(fd, 0)
        except OSError:
            pass
        os.close(fd)  # releases the lock


def _lock(fd: int, folder: Path, what: str) -> None:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: an exclusive byte-range lock instead
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            raise FolderBusyError(f"{what} {str(folder)!r} is in use by another piezostage run; wait for it to "
                                  f"finish or choose another folder") from None
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").split()
        except OSError:
            holder = []
        who = f" (pid {holder[0]}, since {holder[1]})" if len(holder) >= 2 else ""
        raise FolderBusyError(f"{what} {str(folder)!r} is in use by another piezostage run{who}; wait for it to "
                              f"finish or choose another folder") from None
    except OSError as exc:  # a file system without locks (some network mounts): go on unlocked
        if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EINVAL):
            raise DataError(f"cannot lock {what} {str(folder)!r}: {exc.strerror or exc}") from exc
