"""Compile an exported controller with the system C compiler and run it from Python (ctypes).

For verification and timing of the C export (``export_c``), not for deployment: on a target the
generated ``name.c`` is compiled by the target's tool chain. :func:`load_c` compiles ``name.c`` and
a small batch harness into a shared library and returns a :class:`CController`, which satisfies the
:class:`~piezostage.controllers.base.Controller` protocol (``dt``, ``reset()``, ``step()``), so the
C code can also run inside :class:`~piezostage.deploy.loop.RealTimeLoop`.
"""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .base import DeployError

__all__ = ["find_compiler", "load_c", "CController", "CFLAGS"]

#: flags of the verification build: strict C99, warnings are errors, no fused multiply-add
CFLAGS = ("-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off")


def find_compiler(cc: str | None = None) -> str | None:
    """path of the C compiler: ``cc`` if given, else $CC, else ``cc`` / ``gcc`` / ``clang`` on PATH"""
    for cand in ([cc] if cc else [os.environ.get("CC"), "cc", "gcc", "clang"]):
        if cand:
            path = shutil.which(cand)
            if path:
                return path
    return None


def _compile(cc, args, what) -> None:
    proc = subprocess.run([cc, *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise DeployError(f"{what} failed (exit {proc.returncode}): {' '.join([cc, *args])}\n{proc.stderr.strip()}")


_D = ctypes.POINTER(ctypes.c_double)


class CController:
    """A compiled exported controller behind the controller protocol (via ctypes).

    ``step(y, r, r_dot=None, r_ddot=None) -> u`` [m, m, m/s, m/s^2 -> V], ``reset()``,
    ``monitor(name)``, and ``run(y, r, r_dot, r_ddot) -> (u, monitors)`` for a whole sequence in
    one call (the fast path of the verification and of the timing benchmark).

    ``library``: the compiled shared library; ``name`` the C prefix; ``fs`` the rate [Hz];
    ``monitors`` the monitored quantities' names.
    """

    kind = "c-export"

    def __init__(self, library: Path, name: str, fs: float, monitors: tuple):
        self.library = Path(library)
        self.name = name
        self.dt = 1.0 / fs
        self.monitors = tuple(monitors)
        lib = ctypes.CDLL(str(self.library))
        self._lib = lib
        n_state = getattr(lib, f"{name}_n_state")
        n_state.restype = ctypes.c_int
        self.n_state = int(n_state())
        size = getattr(lib, f"{name}_state_doubles")
        size.restype = ctypes.c_int
        self._st = (ctypes.c_double * int(size()))()
        self._cause = getattr(lib, f"{name}_trip_cause")
        self._cause.restype = ctypes.c_int
        self._cause.argtypes = [ctypes.c_void_p]
        self._ktrip = getattr(lib, f"{name}_trip_sample")
        self._ktrip.restype = ctypes.c_long
        self._ktrip.argtypes = [ctypes.c_void_p]
        self._step = getattr(lib, f"{name}_step")
        self._step.restype = ctypes.c_double
        self._step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_double]
        self._reset = getattr(lib, f"{name}_reset")
        self._reset.argtypes = [ctypes.c_void_p]
        self._mon = getattr(lib, f"{name}_monitor")
        self._mon.restype = ctypes.c_double
        self._mon.argtypes = [ctypes.c_void_p, ctypes.c_int]
        self._run = getattr(lib, f"{name}_run")
        self._run.argtypes = [ctypes.c_void_p, _D, _D, _D, _D, ctypes.c_long, _D, _D]
        self._ptr = ctypes.addressof(self._st)
        self.reset()

    def reset(self) -> None:
        self._reset(self._ptr)

    def step(self, y, r, r_dot=None, r_ddot=None) -> float:
        """one control period: measurement ``y`` [m], reference ``r`` [m], ``r_dot`` [m/s], ``r_ddot``
        [m/s^2] (None: derived) -> voltage [V]
        """
        return self._step(self._ptr, y, r, math.nan if r_dot is None else r_dot, math.nan if r_ddot is None else r_ddot)

    def monitor(self, name: str) -> float:
        """the current value of the monitored quantity ``name``"""
        return float(self._mon(self._ptr, self.monitors.index(name)))

    @property
    def state(self) -> np.ndarray:
        """a copy of the C state vector (same layout as the Python kernel's)"""
        return np.array(self._st[: self.n_state], dtype=float)

    @property
    def supervisor_state(self) -> np.ndarray:
        """a copy of the C supervisor state (layout ``controllers.supervisor.SUP_STATE``)"""
        from ..controllers.supervisor import SUP_STATE

        return np.array(self._st[self.n_state:self.n_state + SUP_STATE.size], dtype=float)

    @property
    def repetitive_state(self) -> np.ndarray:
        """a copy of the C repetitive-stage state (layout ``controllers.repetitive.RC_STATE`` and its memory)"""
        from ..controllers.supervisor import SUP_STATE

        return np.array(self._st[self.n_state + SUP_STATE.size:], dtype=float)

    @property
    def tripped(self) -> bool:
        """True once the exported supervisor has tripped (until ``reset()``)"""
        return self._cause(self._ptr) != 0

    @property
    def trip_time(self) -> float:
        """time of the trip since the last reset [s] (NaN when not tripped)"""
        return self._ktrip(self._ptr) * self.dt if self.tripped else math.nan

    def run(self, y, r, r_dot=None, r_ddot=None, *, monitors: bool = True) -> tuple[np.ndarray, dict]:
        """run len(y) periods from the current state in one C loop; returns (u (n,) [V], {monitor: (n,)})
        (``monitors=False``: outputs only, the timing of the bare step)

        ``y``, ``r``, ``r_dot``, ``r_ddot``: the sequences (derivatives derived when None).
        """
        y = np.ascontiguousarray(y, dtype=float).ravel()
        n = y.shape[0]

        def col(v):
            a = np.full(n, math.nan) if v is None else np.ascontiguousarray(v, dtype=float).ravel()
            if a.shape[0] != n:
                raise DeployError(f"run: every input needs {n} samples, got {a.shape[0]}")
            return a

        r, rd, rdd = col(r), col(r_dot), col(r_ddot)
        u = np.empty(n)
        mon = np.empty((n, max(1, len(self.monitors))))
        ptr = lambda a: a.ctypes.data_as(_D)  # noqa: E731
        record = monitors and bool(self.monitors)
        self._run(self._ptr, ptr(y), ptr(r), ptr(rd), ptr(rdd), n, ptr(u), ptr(mon) if record else None)
        return u, ({m: mon[:, j].copy() for j, m in enumerate(self.monitors)} if record else {})

    def __repr__(self):
        return f"CController({self.name!r}, fs={1 / self.dt:g}, library={str(self.library)!r})"


def load_c(controller_or_folder, name: str = "piezo_ctrl", *, cc: str | None = None, build_dir=None,
           flags=CFLAGS) -> CController:
    """Compile an exported controller and load it with ctypes.

    ``controller_or_folder``: a folder holding ``name.h``/``name.c`` written by
    :func:`~piezostage.deploy.c_export.export_c`, or a controller / gain set (exported first into
    ``build_dir``). ``cc``: compiler (default: $CC, ``cc``, ``gcc``, ``clang``). The shared library
    goes to ``build_dir`` (default: a fresh temporary folder). Raises :class:`DeployError` when no
    compiler is found or the build fails (the compiler's message included).

    ``flags``: compiler flags (the default keeps IEEE semantics: no contraction into FMA).
    """
    from ..io import atomic_write_text, ensure_dir
    from . import _c_templates as src
    from .c_export import _check_name, export_c

    name = _check_name(name)
    compiler = find_compiler(cc)
    if compiler is None:
        raise DeployError(f"no C compiler found (tried {cc!r} and $CC, cc, gcc, clang on PATH); install one or pass cc=")
    build = Path(tempfile.mkdtemp(prefix="piezostage-c-")) if build_dir is None else ensure_dir(build_dir)
    if isinstance(controller_or_folder, (str, os.PathLike)):
        folder = Path(controller_or_folder)
        if not (folder / f"{name}.c").is_file() or not (folder / f"{name}.h").is_file():
            raise DeployError(f"folder {str(folder)!r} has no {name}.c / {name}.h (write them with export_c)")
    else:
        folder = build
        export_c(controller_or_folder, folder, name)
    header = (folder / f"{name}.h").read_text()
    fs_line = next((ln for ln in header.splitlines() if ln.startswith(f"#define {name.upper()}_FS ")), None)
    mons = [ln.split('"')[1::2] for ln in (folder / f"{name}.c").read_text().splitlines()
            if f"{name.upper()}_MON_NAME[" in ln]
    if fs_line is None or not mons:
        raise DeployError(f"{str(folder / (name + '.h'))!r} is not a header written by export_c")
    fs = float(fs_line.split()[2])
    monitors = tuple(m for m in mons[0] if m)
    batch = atomic_write_text(build / f"{name}_batch.c", src.BATCH.replace("${name}", name).replace("${NAME}", name.upper()))
    fd, lib_name = tempfile.mkstemp(prefix=f"lib{name}-", suffix=".so", dir=build)  # unique: dlopen caches by path
    os.close(fd)
    lib = Path(lib_name)
    _compile(compiler, [*flags, "-fPIC", "-shared", "-I", str(folder), str(folder / f"{name}.c"), str(batch), "-o",
                        str(lib), "-lm"], f"compiling {name}.c")
    return CController(lib, name, fs, monitors)
