"""Export a designed controller as a self-contained C99 pair ``name.h`` / ``name.c``.

``export_c(controller, folder, name="piezo_ctrl")`` writes the translation of the controller's numba
kernel (AISMC, PID, SMC, SMC-PI) with the packed parameters and the initial state baked in as
``static const double`` arrays, for real-time targets (dSPACE, Speedgoat, NI, microcontrollers)
at 10-20 kHz. The generated API (SI units; see the header's comment block)::

    typedef struct { double s[NAME_N_STATE]; } name_state;
    void   name_reset(name_state *st);
    double name_step(name_state *st, double y_m, double r_m, double r_dot, double r_ddot);  /* -> V */
    double name_monitor(const name_state *st, int which);      /* NAME_MON_K_HAT, ... */
    const char *name_monitor_name(int which);
    int    name_n_state(void);

``r_dot`` / ``r_ddot`` = NAN means "not given", exactly like the Python kernels. No dynamic
allocation, no libc beyond ``<math.h>``, ``double`` throughout. Compiled with ``-ffp-contract=off``
the exported code reproduces the numba kernel to the last bit on the same machine (the tests allow
1e-12 V for libm differences); :func:`piezostage.deploy.c_build.load_c` compiles and loads it with
ctypes for that verification.
"""

from __future__ import annotations

import keyword
import math
import re
from dataclasses import dataclass
from pathlib import Path
from string import Template

import numpy as np

from ..errors import ParameterError
from . import _c_sources as src

__all__ = ["export_c", "CExport", "c_source", "EXPORTABLE_KINDS"]

EXPORTABLE_KINDS = ("aismc", "pid", "smc", "smc-pi")

_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,62}")
_C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary""".split())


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
    """controller kind ("aismc", "pid", "smc", "smc-pi")"""
    fs: float
    """sampling rate the controller was designed for [Hz]"""
    monitors: tuple
    """monitor names in the order of the ``NAME_MON_*`` enum"""


@dataclass(frozen=True, slots=True)
class _Layout:
    """how one kernel maps to C: Python module constants and the C body"""

    kernel: str
    params: tuple   # C parameter index names P_<X> <- module constant _<X>
    state: tuple    # C state index names S_<X> <- module constant _<X>
    body: str
    helpers: str = ""
    extra: tuple = ()  # (C name, module constant) pairs of other indices


def _layouts():
    return {
        "pid": _Layout("controllers/pid.py: pid_step",
                       ("DT", "KP", "KI", "KD", "WF", "UMIN", "UMAX", "FF", "M", "C", "K", "P1", "P3", "P5", "GU",
                        "USAFE", "AW"),
                       ("I", "D", "EP", "UP", "SAT", "N", "R0"), src.PID_BODY),
        "aismc": _Layout("controllers/aismc.py: aismc_step",
                         ("DT", "MODE", "K1", "K2", "VEL", "HGOM", "PO", "LL", "LAM1", "LAM0", "A", "RHO", "K0", "MU",
                          "KMAX", "GAM", "MUBAR", "LAW", "DZ", "GSIG", "KSIG", "L0", "L1", "ZB", "SW", "NP", "NOTCH",
                          "NB0", "NB1", "NB2", "NA1", "NA2", "M", "C", "K", "P1", "P3", "P5", "GU", "S0", "S1", "B0",
                          "B1", "UMIN", "UMAX", "USAFE", "AW", "NTAB", "TAUP", "TAUV", "TAB"),
                         ("X1", "X2", "Z0", "Z1", "I", "E20", "KH", "V0P", "UP", "USP", "SAT", "N", "R0", "W1", "W2",
                          "SV", "V1", "E1"), src.AISMC_BODY),
        "smc": _Layout("controllers/smc.py: smc_step",
                       ("DT", "L1", "L0", "K", "PHI", "PO", "HM", "UMIN", "UMAX", "USAFE", "AW", "M", "C", "KS", "P1",
                        "P3", "P5", "GU"),
                       ("X1", "X2", "I", "UP", "SAT", "N", "R0", "S", "WC"), src.SMC_BODY, src.SMC_HELPERS),
        "smc-pi": _Layout("controllers/smc.py: smc_pi_step",
                          ("DT", "L1", "L0", "K", "PHI", "PO", "HM", "UMIN", "UMAX", "USAFE", "AW", "M", "C", "KS",
                           "P1", "P3", "P5", "GU", "PI_P0", "PI_N", "PI_OFF"),
                          ("X1", "X2", "I", "UP", "SAT", "N", "R0", "S", "WC"), src.SMC_PI_BODY, src.SMC_HELPERS,
                          (("PI_W0", "_PI_W0"), ("S_PLAY0", "_N_STATE"))),
    }


def _module(kind):
    from ..controllers import aismc, pid, smc

    return {"pid": pid, "aismc": aismc, "smc": smc, "smc-pi": smc}[kind]


def _resolve(controller):
    """(kind, controller) of a controller object or gain set"""
    from ..controllers.serialization import KINDS, controller_from_gains

    gains = getattr(controller, "gains", controller)
    for kind, (gcls, _) in KINDS.items():
        if type(gains) is gcls:
            ctrl = controller if getattr(controller, "gains", None) is gains else controller_from_gains(gains)
            return kind, ctrl
    what = getattr(controller, "kind", type(controller).__name__)
    raise ParameterError(f"export_c cannot export controller kind {what!r}: controller must be an AISMC, PID, SMC or "
                         f"SMCPI controller or gain set (exportable kinds: {', '.join(EXPORTABLE_KINDS)}); got "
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
    text = repr(v)
    if "e" not in text and "." not in text:
        text += ".0"
    return text


def _array_lines(values, per_line: int = 4) -> str:
    vals = [_c_double(v) for v in np.asarray(values, dtype=float)]
    if not vals:
        return "    0.0"
    rows = [", ".join(vals[i:i + per_line]) for i in range(0, len(vals), per_line)]
    return ",\n".join("    " + r for r in rows)


def _enum(prefix: str, names, module, extra=()) -> str:
    items = []
    for n in names:
        try:
            idx = getattr(module, "_" + n)
        except AttributeError:
            raise ParameterError(f"the layout of {module.__name__} has no index _{n}: the C export is out of date with "
                                 "the Python kernel") from None
        items.append(f"    {prefix}{n} = {int(idx)}")
    items += [f"    {c} = {int(getattr(module, py))}" for c, py in extra]
    return ",\n".join(items)


def _comment_safe(text: str) -> str:
    return str(text).replace("*/", "* /").replace("/*", "/ *")


def _design_block(kind, gains) -> str:
    """' *   name = value [unit]' lines of every design field and of the nominal model"""
    from ..controllers.serialization import field_units, gains_to_dict
    from ..models.params import PARAM_UNITS

    lines = [f"kind = {kind}", f"fs = {gains.fs!r} [Hz]"]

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
    if kind == "aismc":
        k1, k2 = gains.lqr_gains
        lines.append(f"(derived) LQR gains k1 = {k1!r} [1/s^2], k2 = {k2!r} [1/s]")
        if gains.mode == "fixed_time":
            lines.append(f"(derived) fixed-time gain table: {gains.gain_table().shape[0]} samples, then LQR")
    return "\n".join(" *   " + _comment_safe(line) for line in lines)


def c_source(controller, name: str = "piezo_ctrl") -> tuple[str, str]:
    """the (header, source) texts :func:`export_c` writes, without writing them"""
    name = _check_name(name)
    kind, ctrl = _resolve(controller)
    lay = _layouts()[kind]
    mod = _module(kind)
    bundle = ctrl.kernel
    from .. import __version__

    mons = tuple(bundle.monitors)
    NAME = name.upper()
    mon_ids = [re.sub(r"\W", "_", m).upper() for m in mons]
    subs = dict(
        name=name, NAME=NAME, kind=kind, version=__version__, kernel=lay.kernel,
        fs=_c_double(ctrl.gains.fs), dt=_c_double(ctrl.dt),
        n_params=bundle.params.shape[0], n_state=bundle.state0.shape[0], n_mon=len(mons),
        u_min=_c_double(bundle.params[mod._UMIN]), u_max=_c_double(bundle.params[mod._UMAX]),
        u_safe=_c_double(bundle.params[mod._USAFE]),
        design=_design_block(kind, ctrl.gains),
        mon_enum=",\n".join(f"    {NAME}_MON_{m} = {i}" for i, m in enumerate(mon_ids)) or f"    {NAME}_MON_NONE = -1",
        p_enum=_enum("P_", lay.params, mod), s_enum=_enum("S_", lay.state, mod, lay.extra),
        params=_array_lines(bundle.params), state0=_array_lines(bundle.state0),
        mon_index=", ".join(str(int(bundle.monitors[m])) for m in mons) or "0",
        mon_names=", ".join(f'"{m}"' for m in mons) or '""',
        helpers=src.HELPERS + lay.helpers, body=lay.body,
    )
    return Template(src.HEADER).substitute(subs), Template(src.SOURCE).substitute(subs)


def export_c(controller, folder, name: str = "piezo_ctrl") -> CExport:
    """Write ``folder/name.h`` and ``folder/name.c`` (atomically) for ``controller``.

    ``controller``: an AISMC, PID, SMC or SMCPI controller, or its gain set (e.g. from
    :func:`piezostage.controllers.serialization.load_gains`). ``folder`` is created if needed;
    existing files of the same name are replaced. ``name`` is the C prefix of every symbol.
    Raises :class:`~piezostage.errors.ParameterError` for another controller kind or a bad name.
    """
    from ..io import atomic_write_text, ensure_dir

    header, source = c_source(controller, name)
    kind, ctrl = _resolve(controller)
    out = ensure_dir(folder)
    h = atomic_write_text(out / f"{name}.h", header)
    c = atomic_write_text(out / f"{name}.c", source)
    return CExport(header=h, source=c, name=name, kind=kind, fs=float(ctrl.gains.fs), monitors=tuple(ctrl.kernel.monitors))
