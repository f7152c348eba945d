"""Export a designed controller as a self-contained C99 pair ``name.h`` / ``name.c``.

``export_c(controller, folder, name="piezo_ctrl")`` writes the controller's kernel (any registered
controller family: AISMC, PID, SMC, SMC-PI, or one registered at run time) translated to C from the
numba kernel's own Python source (:mod:`piezostage.controllers._translate`), with the packed parameters
and the initial state baked in as ``static const double`` arrays, for real-time targets (dSPACE,
Speedgoat, NI, microcontrollers) at 10-20 kHz. The index names of the C (``P_DT``, ``S_KH``, ...)
are the family's :class:`~piezostage.controllers.layout.Layout`, emitted as C enums. The generated
API (SI units; see the header's comment block)::

    typedef struct { double s[NAME_N_STATE]; } name_state;
    void   name_reset(name_state *st);
    double name_step(name_state *st, double y_m, double r_m, double r_dot, double r_ddot);  /* -> V */
    double name_monitor(const name_state *st, int which);      /* NAME_MON_K_HAT, ... */
    const char *name_monitor_name(int which);
    int    name_n_state(void);

``r_dot`` / ``r_ddot`` = NAN means "not given", exactly like the Python kernels. No dynamic
allocation, no libc beyond ``<math.h>``, ``double`` throughout. Compiled with ``-ffp-contract=off``
the exported code reproduces the numba kernel to the last bit on the same machine (the tests allow
1e-12 V for libm's tanh); :func:`piezostage.deploy.c_build.load_c` compiles and loads it with ctypes
for that verification. A kernel construct the translation does not support is a
:class:`~piezostage.controllers._translate.KernelTranslationError` naming the construct and its line.
"""

from __future__ import annotations

import keyword
import math
import re
from dataclasses import dataclass
from pathlib import Path
from string import Template

import numpy as np

from ..controllers import registry
from ..controllers.repetitive import RC_PARAMS, RC_STATE, repeat
from ..controllers.supervisor import SUP_PARAMS, SUP_STATE, supervise
from ..errors import ParameterError
from . import _c_templates as src
from ..controllers._translate import KernelTranslationError, c_literal, translate_kernel

__all__ = ["export_c", "CExport", "c_source", "EXPORTABLE_KINDS", "KernelTranslationError"]

_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,62}")
_C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary""".split())


def __getattr__(name):
    if name == "EXPORTABLE_KINDS":  # live: every registered family is exportable
        return registry.names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True, slots=True)
class CExport:
    """What :func:`export_c` wrote."""

    header: Path
    """the header ``name.h``"""
    source: Path
    """the implementation ``name.c``"""
    name: str
    """C prefix of every exported symbol"""
    kind: str
    """controller kind (the family name: "aismc", "pid", "smc", "smc-pi", ...)"""
    fs: float
    """sampling rate the controller was designed for [Hz]"""
    monitors: tuple
    """monitor names in the order of the ``NAME_MON_*`` enum"""


def _resolve(controller):
    """(family, controller) of a controller object or gain set"""
    gains = getattr(controller, "gains", controller)
    fam = registry.family_of(type(gains))
    if fam is not None and type(gains) is fam.gains:
        ctrl = controller if getattr(controller, "gains", None) is gains else fam.make(gains)
        return fam, ctrl
    what = getattr(controller, "kind", type(controller).__name__)
    raise ParameterError(f"export_c cannot export controller kind {what!r}: controller must be a controller or gain set "
                         f"of a registered family (exportable kinds: {', '.join(registry.names())}); got "
                         f"{type(controller).__name__}")


def _check_name(name) -> str:
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name) or name in _C_KEYWORDS or keyword.iskeyword(name):
        raise ParameterError(f"name must be a C identifier (letters, digits, '_', not starting with a digit, at most 63 "
                             f"characters, not a C keyword), got {name!r}")
    return name


def _c_double(v: float) -> str:
    """exact C literal of a double (17 significant digits round-trip)"""
    v = float(v)
    if not math.isfinite(v):
        raise ParameterError(f"cannot export a non-finite parameter value {v!r}")
    return c_literal(v)


def _array_lines(values, per_line: int = 4) -> str:
    vals = [_c_double(v) for v in np.asarray(values, dtype=float)]
    if not vals:
        return "    0.0"
    rows = [", ".join(vals[i:i + per_line]) for i in range(0, len(vals), per_line)]
    return ",\n".join("    " + r for r in rows)


def _comment_safe(text: str) -> str:
    return str(text).replace("*/", "* /").replace("/*", "/ *")


def _design_block(fam, gains) -> str:
    """' *   name = value [unit]' lines of every design field and of the nominal model"""
    from ..controllers.serialization import field_units, gains_to_dict
    from ..models.params import PARAM_UNITS

    lines = [f"kind = {fam.name}", f"fs = {gains.fs!r} [Hz]"]

    def add(prefix, d, units):
        for key, v in d.items():
            if isinstance(v, dict):
                sub_units = PARAM_UNITS if key in ("model", "feedforward") else field_units(type(getattr(gains, key)))
                add(f"{prefix}{key}.", v, sub_units)
                continue
            if key == "fs" and not prefix:
                continue
            unit = units.get(key, "-" if not isinstance(v, str) else "")
            lines.append(f"{prefix}{key} = {v!r}" + (f" [{unit}]" if unit and not isinstance(v, (str, bool)) else ""))

    add("", gains_to_dict(gains), field_units(type(gains)))
    if fam.c_notes is not None:
        lines += list(fam.c_notes(gains))
    return "\n".join(" *   " + _comment_safe(line) for line in lines)


def _voltage_notes(fam, params) -> tuple[str, str]:
    """(", already clipped to [lo, hi] V", " (u_safe = v V before the first valid sample)") from the
    family's layout fields UMIN, UMAX, USAFE where it has them"""
    lay = fam.params
    rng = (f", already clipped to [{_c_double(params[lay['UMIN']])}, {_c_double(params[lay['UMAX']])}] V"
           if "UMIN" in lay.index and "UMAX" in lay.index else "")
    safe = (f" (u_safe = {_c_double(params[lay['USAFE']])} V before the first valid sample)"
            if "USAFE" in lay.index else "")
    return rng, safe


def c_source(controller, name: str = "piezo_ctrl") -> tuple[str, str]:
    """the (header, source) texts :func:`export_c` writes, without writing them

    ``controller``: a controller or gain set; ``name``: the C prefix.
    """
    name = _check_name(name)
    fam, ctrl = _resolve(controller)
    bundle = ctrl.kernel
    NAME = name.upper()
    ck = translate_kernel(bundle.step, layouts=(fam.params, fam.state), name=name, function=f"{name}_control",
                          static=True)
    sv = translate_kernel(supervise, layouts=(SUP_PARAMS, SUP_STATE), name=name, function=f"{name}_supervise",
                          static=True, params_array=f"{NAME}_SV_PARAMS", state="sv")
    q, w0 = ctrl.supervisor_kernel
    rc = translate_kernel(repeat, layouts=(RC_PARAMS, RC_STATE), name=name, function=f"{name}_repeat",
                          static=True, params_array=f"{NAME}_RC_PARAMS", state="rc")
    g, m0 = ctrl.repetitive_kernel
    if np.any(m0 != 0.0):  # the C reset empties the memory: zeros
        raise ParameterError("export_c: the repetitive stage's initial state must be zeros")
    from .. import __version__

    mons = tuple(bundle.monitors)
    mon_ids = [re.sub(r"\W", "_", m).upper() for m in mons]
    u_range, u_safe = _voltage_notes(fam, bundle.params)
    py = bundle.step.py_func
    enums = []
    whats = ["packed parameters", "state vector"] + ["indices"] * (len(ck.layouts) - 2)
    whats += ["supervisor parameters", "supervisor state"] + ["indices"] * (len(sv.layouts) - 2)
    whats += ["repetitive-stage parameters", "repetitive-stage state"] + ["indices"] * (len(rc.layouts) - 2)
    for lay, what in zip(ck.layouts + sv.layouts + rc.layouts, whats):
        enums.append(f"/* {what}: layout {lay.module}.{_layout_name(lay)} */\nenum {{\n{lay.c_enum()}\n}};")
    helpers = []
    # a helper two of them use is written once
    for text in (ck.helpers + "\n\n" + sv.helpers + "\n\n" + rc.helpers).split("\n\n"):
        if text.strip() and text not in helpers:
            helpers.append(text)
    subs = dict(
        name=name, NAME=NAME, kind=fam.name, version=__version__, kernel=f"{py.__module__}.{py.__name__}",
        fs=_c_double(ctrl.gains.fs), dt=_c_double(ctrl.dt),
        n_params=bundle.params.shape[0], n_state=bundle.state0.shape[0], n_mon=len(mons),
        u_range=u_range, u_safe=u_safe,
        design=_design_block(fam, ctrl.gains),
        mon_enum=",\n".join(f"    {NAME}_MON_{m} = {i}" for i, m in enumerate(mon_ids)) or f"    {NAME}_MON_NONE = -1",
        enums="\n".join(enums),
        params=_array_lines(bundle.params), state0=_array_lines(bundle.state0),
        mon_index=", ".join(str(int(bundle.monitors[m])) for m in mons) or "0",
        mon_names=", ".join(f'"{m}"' for m in mons) or '""',
        helpers="\n\n".join(helpers), step=ck.step + "\n\n" + sv.step + "\n\n" + rc.step,
        n_sv_params=q.shape[0], n_sv_state=w0.shape[0], sv_params=_array_lines(q), sv_state0=_array_lines(w0),
        supervisor=_supervisor_block(ctrl.supervisor),
        n_rc_params=g.shape[0], n_rc_state=m0.shape[0], rc_params=_array_lines(g),
        repetitive=_repetitive_block(ctrl.repetitive),
    )
    return Template(src.HEADER).substitute(subs), Template(src.SOURCE).substitute(subs)


def _supervisor_block(sup) -> str:
    """' *   name = value' lines of the supervisor's settings"""
    if not sup.enabled:
        return " *   off (the controller's voltage passes unchanged)"
    return "\n".join(f" *   {_comment_safe(k)} = {v!r}" for k, v in sup.to_dict().items())


def _repetitive_block(rc) -> str:
    """' *   name = value' lines of the repetitive stage's settings"""
    if rc is None:
        return " *   off (the reference passes unchanged)"
    return "\n".join(f" *   {_comment_safe(k)} = {v!r}" for k, v in rc.to_dict().items())


def _layout_name(lay) -> str:
    """the module-level name a layout is bound to (for the comment above its enum)"""
    import sys

    mod = sys.modules.get(lay.module)
    for k, v in vars(mod).items() if mod is not None else ():
        if v is lay:
            return k
    return "Layout"


def export_c(controller, folder, name: str = "piezo_ctrl") -> CExport:
    """Write ``folder/name.h`` and ``folder/name.c`` (atomically) for ``controller``.

    ``controller``: a controller of a registered family (AISMC, PID, SMC, SMCPI, ...) or its gain
    set (e.g. from :func:`piezostage.controllers.serialization.load_gains`). ``folder`` is created
    if needed; existing files of the same name are replaced. ``name`` is the C prefix of every
    symbol. Raises :class:`~piezostage.errors.ParameterError` for an unregistered controller or a
    bad name, and its subclass :class:`KernelTranslationError` (naming the construct and line) for
    a kernel the translation does not support.
    """
    from ..io import atomic_write_text, ensure_dir

    header, source = c_source(controller, name)
    fam, ctrl = _resolve(controller)
    out = ensure_dir(folder)
    h = atomic_write_text(out / f"{name}.h", header)
    c = atomic_write_text(out / f"{name}.c", source)
    return CExport(header=h, source=c, name=name, kind=fam.name, fs=float(ctrl.gains.fs),
                   monitors=tuple(ctrl.kernel.monitors))
