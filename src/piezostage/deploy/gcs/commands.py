"""The GCS command table of the virtual controller: syntax, argument checks and answers.

One record per command (:data:`COMMANDS`): its handler, a one-line help (``HLP?`` is built from
the table) and, for the queries that wait on time in lockstep, what they wait for. Handlers parse
their arguments, call the :class:`~piezostage.deploy.gcs.machine.VirtualController` and return the
answer text (a query), ``None`` (a command) or an iterator of byte chunks (``DRR?``, streamed).
A bad argument raises :class:`~piezostage.deploy.gcs.errors.GCSFault` with PI's error number.

Answer format (GCS 2.0): one ``item=value`` per line; every line but the last ends with a space
before the line feed, so that a client knows more lines follow. Numbers are written in the
shortest form that reads back to the same double (Python's ``repr``), so nothing is lost in transit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from ... import __version__
from .errors import GCSFault
from .machine import (
    AXES,
    N_GENERATORS,
    N_RECORD_TABLES,
    N_WAVE_TABLES,
    RECORD_OPTIONS,
    RECORD_UNITS,
    TRIGGER_SOURCES,
)

__all__ = ["Command", "COMMANDS", "PARAMETERS", "IDENTITY", "CONTROL_CHARACTERS", "lines", "number"]

IDENTITY = f"piezostage, VGCS-3 virtual controller (digital twin), 0, {__version__}"
"""the ``*IDN?`` answer: vendor, model, serial number, firmware version"""

#: single-character commands (sent without a line feed) -> their GCS name
CONTROL_CHARACTERS = {3: "#3", 5: "#5", 7: "#7", 8: "#8", 9: "#9", 24: "#24"}


@dataclass(frozen=True)
class Command:
    """one GCS command of the virtual controller"""

    name: str
    handler: Callable
    help: str
    wait: Callable | None = None
    """lockstep only: called (without the lock) before the handler, advances time as the query needs"""
    triggers: bool = True
    """a command (not a query) that counts as "the next command" for the recorder's trigger 2"""

    @property
    def query(self) -> bool:
        """True when the command answers (a query)"""
        return self.name.endswith("?") or self.name in ("#3", "#5", "#7", "#8", "#9")


COMMANDS: dict[str, Command] = {}


def _command(name: str, help: str, *, wait=None, triggers: bool = True):
    def deco(fn):
        COMMANDS[name] = Command(name, fn, help, wait, triggers and not (name.endswith("?") or name.startswith("#")))
        return fn
    return deco


# -- formatting and argument parsing ------------------------------------------------------------
def number(x) -> str:
    """a float as the shortest text that reads back to the same double"""
    return repr(float(x))


def lines(rows) -> str:
    """GCS multi-line answer: ``row \\n`` for every row but the last, which ends ``row\\n``"""
    rows = list(rows)
    return " \n".join(rows) + "\n" if rows else "\n"


def _float(tok: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise GCSFault("PI_CNTR_INVALID_REAL_NR", repr(tok)) from None
    if not math.isfinite(v):
        raise GCSFault("PI_CNTR_INVALID_REAL_NR", repr(tok))
    return v


def _int(tok: str) -> int:
    try:
        return int(tok, 0)
    except ValueError:
        try:  # "1.0"-style integers are accepted, as PI's parsers do
            v = float(tok)
        except ValueError:
            raise GCSFault("PI_CNTR_PARAM_SYNTAX", f"not an integer: {tok!r}") from None
        if not (math.isfinite(v) and v == int(v)):
            raise GCSFault("PI_CNTR_PARAM_SYNTAX", f"not an integer: {tok!r}") from None
        return int(v)


def _bool(tok: str) -> bool:
    v = _int(tok)
    if v not in (0, 1):
        raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"{tok!r} is not 0 or 1")
    return bool(v)


def _axis(tok: str) -> int:
    if tok not in AXES:
        raise GCSFault("PI_CNTR_INVALID_AXIS_IDENTIFIER", repr(tok))
    return AXES.index(tok)


def _axes(args) -> list[int]:
    return [_axis(a) for a in args] if args else [0, 1, 2]


def _pairs(args, conv) -> list[tuple[str, object]]:
    if not args:
        raise GCSFault("PI_CNTR_MISSING_PARAM")
    if len(args) % 2:
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", "items and values must come in pairs")
    return [(args[j], conv(args[j + 1])) for j in range(0, len(args), 2)]


def _index(tok: str, n: int, what: str, fault="PI_CNTR_PARAM_OUT_OF_RANGE") -> int:
    v = _int(tok)
    if not 1 <= v <= n:
        raise GCSFault(fault, f"{what} {tok!r} not in 1..{n}")
    return v


def _ids(args, n, what, fault="PI_CNTR_PARAM_OUT_OF_RANGE") -> list[int]:
    return [_index(a, n, what, fault) for a in args] if args else list(range(1, n + 1))


def _per_axis(idx, value) -> str:
    return lines(f"{AXES[i]}={value(i)}" for i in idx)


# -- identification -------------------------------------------------------------------------------
@_command("*IDN?", "Get device identification")
def _idn(m, args):
    return IDENTITY + "\n"


@_command("CSV?", "Get current GCS syntax version")
def _csv(m, args):
    return "2.0\n"


@_command("VER?", "Get versions of firmware and drivers")
def _ver(m, args):
    return lines([f"piezostage {__version__}: virtual GCS controller", m.describe()])


@_command("SSN?", "Get device serial number")
def _ssn(m, args):
    return "0\n"


@_command("HLP?", "Get list of available commands")
def _hlp(m, args):
    rows = ["The following commands are valid:"]
    rows += [f"{c.name} {c.help}" for c in COMMANDS.values()]
    rows.append("end of help")
    return lines(rows)


@_command("SAI?", "Get list of current axis identifiers")
def _sai(m, args):
    if args and [a.upper() for a in args] != ["ALL"]:
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", "SAI? takes no argument or ALL")
    return lines(AXES)


@_command("ERR?", "Get error number (and reset it)")
def _err(m, args):  # answered by the server from the connection's own error register
    raise AssertionError("ERR? is handled by the session")


@_command("RBT", "Reboot: back to the state at power-on (clock at 0, plant at rest)")
def _rbt(m, args):
    m.reboot()


@_command("TNR?", "Get number of record tables")
def _tnr(m, args):
    return f"{N_RECORD_TABLES}\n"


@_command("TWG?", "Get number of wave generators")
def _twg(m, args):
    return f"{N_GENERATORS}\n"


# -- parameters ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    name: str
    kind: str           # INT or FLOAT
    get: Callable
    set: Callable | None = None


def _set_tolerance(m, i, v):
    if not v > 0:
        raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", "the on-target tolerance must be > 0 um")
    m.on_target_tolerance[i] = v


def _set_settling(m, i, v):
    if not v >= 0:
        raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", "the settling time must be >= 0 s")
    m.settling_time[i] = v


#: parameter id -> Parameter (items are the axes 1..3; system values answer for every item)
PARAMETERS: dict[int, Parameter] = {
    0x07000000: Parameter("Range limit min [um]", "FLOAT", lambda m, i: m.travel[0]),
    0x07000001: Parameter("Range limit max [um]", "FLOAT", lambda m, i: m.travel[1]),
    0x07000900: Parameter("On target tolerance [um]", "FLOAT", lambda m, i: m.on_target_tolerance[i], _set_tolerance),
    0x07000901: Parameter("Settling time [s]", "FLOAT", lambda m, i: m.settling_time[i], _set_settling),
    0x0E000200: Parameter("Servo update time [s]", "FLOAT", lambda m, i: m.dt),
    0x16000200: Parameter("Data recorder max points (all tables)", "INT",
                          lambda m, i: m.record_points * N_RECORD_TABLES),
    0x16000300: Parameter("Data recorder tables", "INT", lambda m, i: N_RECORD_TABLES),
}


def _param_id(tok: str) -> int:
    pid = _int(tok)
    if pid not in PARAMETERS:
        raise GCSFault("PI_CNTR_UNKNOWN_PARAMETER", tok)
    return pid


def _param_value(p: Parameter, v) -> str:
    return str(int(v)) if p.kind == "INT" else number(v)


@_command("HPA?", "Get list of available parameters")
def _hpa(m, args):
    rows = ["The following parameters are valid:"]
    rows += [f"0x{pid:08X}=\t0\t{len(AXES)}\t{p.kind}\tpiezostage\t{p.name}" for pid, p in PARAMETERS.items()]
    rows.append("end of help")
    return lines(rows)


@_command("SPA?", "Get volatile memory parameters")
def _spa_q(m, args):
    if not args:
        pairs = [(a, pid) for a in AXES for pid in PARAMETERS]
    else:
        pairs = _pairs(args, _param_id)
    rows = []
    for item, pid in pairs:
        i = _axis(item)
        p = PARAMETERS[pid]
        rows.append(f"{item} 0x{pid:08X}={_param_value(p, p.get(m, i))}")
    return lines(rows)


@_command("SPA", "Set volatile memory parameters")
def _spa(m, args):
    if len(args) % 3 or not args:
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", "SPA takes item, parameter, value triples")
    todo = []
    for j in range(0, len(args), 3):
        i = _axis(args[j])
        pid = _param_id(args[j + 1])
        p = PARAMETERS[pid]
        if p.set is None:
            raise GCSFault("PI_CNTR_READ_ONLY_PARAMETER", f"0x{pid:08X}")
        todo.append((p, i, _float(args[j + 2])))
    for p, i, v in todo:
        p.set(m, i, v)


# -- servo, motion, open loop ------------------------------------------------------------------------
@_command("SVO", "Set servo mode (closed loop 1, open loop 0)")
def _svo(m, args):
    pairs = [(_axis(a), v) for a, v in _pairs(args, _bool)]
    for i, on in pairs:  # all or nothing: check first
        if m.generators[i].running:
            raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"axis {AXES[i]}")
    for i, on in pairs:
        m.set_servo(i, on)


@_command("SVO?", "Get servo mode")
def _svo_q(m, args):
    return _per_axis(_axes(args), lambda i: int(m.servo[i]))


def _set_all(m, args, *, check, apply, base=None):
    """(axis, value) pairs, all or nothing: every pair is checked before any is applied; ``base(i)``
    makes the values relative"""
    pairs = [(_axis(a), v) for a, v in _pairs(args, _float)]
    if base is not None:
        pairs = [(i, base(i) + v) for i, v in pairs]
    for i, v in pairs:
        check(i, v)
    for i, v in pairs:
        apply(i, v)
    m.command_event("position")


@_command("MOV", "Set target position [um]")
def _mov(m, args):
    _set_all(m, args, check=m.check_move, apply=m.move)


@_command("MVR", "Set target relative to current target [um]")
def _mvr(m, args):
    _set_all(m, args, check=m.check_move, apply=m.move, base=lambda i: m.target[i])


@_command("MOV?", "Get target position [um]")
def _mov_q(m, args):
    return _per_axis(_axes(args), lambda i: number(m.target[i]))


@_command("POS?", "Get real position [um]")
def _pos_q(m, args):
    return _per_axis(_axes(args), lambda i: number(m.position(i)))


@_command("#3", "Get real position [um] (single character)")
def _pos_c(m, args):
    return _pos_q(m, [])


def _wait_on_target(m, args):
    idx = _axes(args)
    m.wait_until(lambda: all(m.on_target(i) or not m.servo[i] for i in idx), horizon=1.0)


@_command("ONT?", "Get on-target state", wait=_wait_on_target)
def _ont_q(m, args):
    return _per_axis(_axes(args), lambda i: int(m.on_target(i)))


def _wait_still(m, args):
    m.wait_until(lambda: not any(m.moving(i) for i in range(3)), horizon=1.0)


@_command("#5", "Request motion status (single character)", wait=_wait_still)
def _moving(m, args):
    return f"{sum(1 << i for i in range(3) if m.moving(i)):X}\n"


@_command("#7", "Request controller ready status (single character)")
def _ready(m, args):
    return "\xb1\n"


@_command("#8", "Query if macro is running (single character)")
def _macro(m, args):
    return "0\n"


@_command("TMN?", "Get minimum commandable position [um]")
def _tmn(m, args):
    return _per_axis(_axes(args), lambda i: number(m.travel[0]))


@_command("TMX?", "Get maximum commandable position [um]")
def _tmx(m, args):
    return _per_axis(_axes(args), lambda i: number(m.travel[1]))


@_command("SVA", "Set open-loop value [V]")
def _sva(m, args):
    _set_all(m, args, check=m.check_openloop, apply=m.set_openloop)


@_command("SVR", "Set open-loop value relative to the current one [V]")
def _svr(m, args):
    _set_all(m, args, check=m.check_openloop, apply=m.set_openloop, base=lambda i: m.openloop[i])


@_command("SVA?", "Get open-loop value [V]")
def _sva_q(m, args):
    return _per_axis(_axes(args), lambda i: number(m.openloop[i]))


@_command("VOL?", "Get voltage of output channel [V]")
def _vol_q(m, args):
    idx = [_index(a, 3, "output channel", "PI_CNTR_ILLEGAL_AXIS") - 1 for a in args] if args else [0, 1, 2]
    return _per_axis(idx, lambda i: number(m.voltage(i)))


@_command("STP", "Stop all axes and wave generators (sets error 10)")
def _stp(m, args):
    if args:
        raise GCSFault("PI_CNTR_PARAM_NR", "STP takes no argument")
    m.stop()
    raise GCSFault("PI_CNTR_STOP")


@_command("HLT", "Halt axes and their wave generators (sets error 10)")
def _hlt(m, args):
    m.stop(_axes(args))
    raise GCSFault("PI_CNTR_STOP")


@_command("#24", "Stop all (single character, sets error 10)")
def _stop_all(m, args):
    m.stop()
    raise GCSFault("PI_CNTR_STOP")


# -- wave tables and generators --------------------------------------------------------------------
def _table(tok):
    return _index(tok, N_WAVE_TABLES, "wave table")


def _generator(tok):
    return _index(tok, N_GENERATORS, "wave generator") - 1


@_command("WAV", "Set waveform definition (PNT, LIN)")
def _wav(m, args):
    if len(args) < 3:
        raise GCSFault("PI_CNTR_MISSING_PARAM", "WAV <table> <X|&|+> <type> ...")
    table = _table(args[0])
    mode = args[1]
    if mode not in ("X", "&", "+"):
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", f"append mode must be X, & or +, got {mode!r}")
    kind = args[2].upper()
    rest = args[3:]
    if kind == "PNT":
        if len(rest) < 3:
            raise GCSFault("PI_CNTR_MISSING_PARAM", "WAV <t> <mode> PNT <first> <n> <point> ...")
        first, n = _int(rest[0]), _int(rest[1])
        pts = rest[2:]
        if n != len(pts) or n < 1:
            raise GCSFault("PI_CNTR_PARAM_NR", f"{n} points announced, {len(pts)} given")
        m.write_wave(table, mode, first, np.array([_float(p) for p in pts]))
    elif kind == "LIN":
        if len(rest) != 6:
            raise GCSFault("PI_CNTR_PARAM_NR", "WAV <t> <mode> LIN <seglength> <amp> <offset> <n> <start> <speedupdown>")
        seg, amp, off = _int(rest[0]), _float(rest[1]), _float(rest[2])
        n, start, sud = _int(rest[3]), _int(rest[4]), _int(rest[5])
        m.write_wave(table, mode, 1 if mode == "X" else (m.tables[table - 1].size + 1 if mode == "&" else 1),
                     line_segment(seg, amp, off, n, start, sud))
    else:
        raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"wave type {args[2]!r} (this controller knows PNT and LIN)")
    m.command_event("other")


def line_segment(seglength: int, amplitude: float, offset: float, n: int, start: int, speedupdown: int) -> np.ndarray:
    """the LIN wave segment: ``seglength`` points that hold ``offset`` up to point ``start`` (0-based),
    rise linearly by ``amplitude`` over the next ``n`` points (the speed ramping up and down with a
    raised-cosine profile over ``speedupdown`` points at either end), then hold ``offset + amplitude``"""
    if not (1 <= seglength <= 2 ** 22 and 2 <= n and 0 <= start and start + n <= seglength
            and 0 <= 2 * speedupdown <= n):
        raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"LIN segment {seglength}, points {n}, start {start}, "
                       f"speed up/down {speedupdown}")
    speed = np.ones(n - 1)
    s = speedupdown
    if s > 0:
        ramp = 0.5 * (1.0 - np.cos(np.pi * (np.arange(s) + 0.5) / s))
        speed[:s] = ramp[: min(s, n - 1)]
        speed[n - 1 - s:] = np.minimum(speed[n - 1 - s:], ramp[::-1][: s])
    path = np.concatenate([[0.0], np.cumsum(speed)])
    path /= path[-1]
    out = np.full(seglength, offset + amplitude)
    out[:start] = offset
    out[start:start + n] = offset + amplitude * path
    return out


@_command("WAV?", "Get waveform parameters (1: number of points)")
def _wav_q(m, args):
    if len(args) % 2:
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", "WAV? takes table, parameter pairs")
    pairs = [(_table(args[j]), _int(args[j + 1])) for j in range(0, len(args), 2)] or \
        [(t, 1) for t in range(1, N_WAVE_TABLES + 1)]
    for _, p in pairs:
        if p != 1:
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"wave table parameter {p} (this controller knows 1)")
    return lines(f"{t} {p}={m.tables[t - 1].size}" for t, p in pairs)


@_command("WMS?", "Get maximum wave table size [points]")
def _wms_q(m, args):
    return lines(f"{t}={m.wave_points}" for t in _ids(args, N_WAVE_TABLES, "wave table"))


@_command("WCL", "Clear wave table")
def _wcl(m, args):
    if not args:
        raise GCSFault("PI_CNTR_MISSING_PARAM")
    for t in [_table(a) for a in args]:
        m.clear_wave(t)


@_command("WSL", "Connect wave table to wave generator (0: none)")
def _wsl(m, args):
    for g, t in [(_generator(a), v) for a, v in _pairs(args, _int)]:
        if not 0 <= t <= N_WAVE_TABLES:
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"wave table {t}")
        m.select_table(g, t)


@_command("WSL?", "Get connected wave table")
def _wsl_q(m, args):
    return lines(f"{g}={m.generators[g - 1].table}" for g in _ids(args, N_GENERATORS, "wave generator"))


@_command("WGC", "Set number of output cycles (0: until stopped)")
def _wgc(m, args):
    for g, n in [(_generator(a), v) for a, v in _pairs(args, _int)]:
        if n < 0:
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"cycles {n}")
        if m.generators[g].running:
            raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"wave generator {g + 1}")
        m.generators[g].cycles = n


@_command("WGC?", "Get number of output cycles")
def _wgc_q(m, args):
    return lines(f"{g}={m.generators[g - 1].cycles}" for g in _ids(args, N_GENERATORS, "wave generator"))


@_command("WTR", "Set wave table rate [servo cycles per point] and interpolation (0)")
def _wtr(m, args):
    if not args or len(args) % 3:
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", "WTR takes generator, rate, interpolation triples")
    todo = []
    for j in range(0, len(args), 3):
        g = _int(args[j])
        rate, interp = _int(args[j + 1]), _int(args[j + 2])
        if not 0 <= g <= N_GENERATORS:
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"wave generator {g}")
        if rate < 1 or interp != 0:
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"rate {rate} (>= 1), interpolation {interp} (0)")
        gens = range(N_GENERATORS) if g == 0 else [g - 1]
        for i in gens:
            if m.generators[i].running:
                raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"wave generator {i + 1}")
        todo += [(i, rate) for i in gens]
    for i, rate in todo:
        m.generators[i].rate = rate


@_command("WTR?", "Get wave table rate and interpolation")
def _wtr_q(m, args):
    return lines(f"{g}={m.generators[g - 1].rate} 0" for g in _ids(args, N_GENERATORS, "wave generator"))


@_command("WGO", "Start (1) or stop (0) wave generator")
def _wgo(m, args):
    pairs = [(_generator(a), v) for a, v in _pairs(args, _int)]
    for g, mode in pairs:
        if mode not in (0, 1):
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"start mode {mode} (this controller knows 0 and 1)")
        gen = m.generators[g]
        if mode == 1 and not gen.running and (gen.table == 0 or m.tables[gen.table - 1].size == 0):
            raise GCSFault("PI_CNTR_NO_WAVE_SELECTED", f"wave generator {g + 1}")
    started = False
    for g, mode in pairs:
        if mode == 1:
            started |= not m.generators[g].running
            m.start_generator(g)
        else:
            m._stop_generator(g)
    if started:
        m.command_event("wave")


@_command("WGO?", "Get wave generator start mode")
def _wgo_q(m, args):
    return lines(f"{g}={int(m.generators[g - 1].running)}" for g in _ids(args, N_GENERATORS, "wave generator"))


def _wait_generators(m, args):
    m.wait_generators()


@_command("#9", "Get wave generator status (single character)", wait=_wait_generators)
def _gen_running(m, args):
    return f"{sum(1 << i for i, g in enumerate(m.generators) if g.running):X}\n"


@_command("WGN?", "Get number of finished output cycles", wait=_wait_generators)
def _wgn_q(m, args):
    return lines(f"{g}={m.finished_cycles(g - 1)}" for g in _ids(args, N_GENERATORS, "wave generator"))


# -- data recorder -----------------------------------------------------------------------------------
def _rec_table(tok):
    return _index(tok, N_RECORD_TABLES, "record table", "PI_CNTR_INVALID_RECORDER_CHAN")


@_command("HDR?", "Get data recorder options")
def _hdr(m, args):
    rows = ["#RecordOptions"]
    rows += [f"{k}={v}" for k, v in RECORD_OPTIONS.items()]
    rows.append("#TriggerOptions")
    rows += [f"{k}={v}" for k, v in TRIGGER_SOURCES.items()]
    rows += ["#Additional information", f"{m.record_points} datapoints per table",
             f"{N_RECORD_TABLES} record tables", "end of help"]
    return lines(rows)


@_command("DRC", "Set data recorder configuration (table, source, option)", triggers=False)
def _drc(m, args):
    if not args or len(args) % 3:
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", "DRC takes table, source, option triples")
    todo = []
    for j in range(0, len(args), 3):
        t = _rec_table(args[j])
        src = args[j + 1]
        opt = _int(args[j + 2])
        if opt not in RECORD_OPTIONS:
            raise GCSFault("PI_CNTR_INVALID_RECORDER_SRC_OPT", str(opt))
        if src not in AXES:
            raise GCSFault("PI_CNTR_INVALID_RECORDER_SRC_CHAN", repr(src))
        todo.append((t, src, opt))
    for t, src, opt in todo:
        m.configure_recorder(table=t, source=src, option=opt)


@_command("DRC?", "Get data recorder configuration")
def _drc_q(m, args):
    return lines(f"{t}={m.recorder.config[t - 1][0]} {m.recorder.config[t - 1][1]}"
                 for t in _ids(args, N_RECORD_TABLES, "record table", "PI_CNTR_INVALID_RECORDER_CHAN"))


@_command("DRT", "Set data recorder trigger source (table 0: all)", triggers=False)
def _drt(m, args):
    if not args or len(args) % 3:
        raise GCSFault("PI_CNTR_PARAM_SYNTAX", "DRT takes table, source, value triples")
    triggers = set()
    for j in range(0, len(args), 3):
        t = _int(args[j])
        if not 0 <= t <= N_RECORD_TABLES:
            raise GCSFault("PI_CNTR_INVALID_RECORDER_CHAN", str(t))
        src = _int(args[j + 1])
        if src not in TRIGGER_SOURCES:
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"trigger source {src}")
        triggers.add(src)
    if len(triggers) > 1:
        raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", "this controller has one trigger for all record tables")
    m.configure_recorder(trigger=triggers.pop())


@_command("DRT?", "Get data recorder trigger source")
def _drt_q(m, args):
    return lines(f"{t}={m.recorder.trigger} 0"
                 for t in _ids(args, N_RECORD_TABLES, "record table", "PI_CNTR_INVALID_RECORDER_CHAN"))


@_command("RTR", "Set record table rate [servo cycles per point]", triggers=False)
def _rtr(m, args):
    if len(args) != 1:
        raise GCSFault("PI_CNTR_PARAM_NR", "RTR <servo cycles>")
    rate = _int(args[0])
    if not 1 <= rate <= 10000:
        raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"record table rate {rate}")
    m.configure_recorder(rate=rate)


@_command("RTR?", "Get record table rate")
def _rtr_q(m, args):
    return f"{m.recorder.rate}\n"


def _wait_recorded(m, args):
    if m.recorder.active:
        if m.generators_end() is not None:
            m.wait_generators()
        else:
            m.poll()


@_command("DRL?", "Get number of recorded points", wait=_wait_recorded)
def _drl_q(m, args):
    return lines(f"{t}={m.recorder.n}"
                 for t in _ids(args, N_RECORD_TABLES, "record table", "PI_CNTR_INVALID_RECORDER_CHAN"))


@_command("DRR?", "Read recorded data (offset, number of points, tables)")
def _drr_q(m, args):
    rec = m.recorder
    if len(args) == 1:
        raise GCSFault("PI_CNTR_PARAM_NR", "DRR? [<offset> <number> [<table> ...]]")
    if args:
        first, count = _int(args[0]), _int(args[1])
        tables = _ids(args[2:], N_RECORD_TABLES, "record table", "PI_CNTR_INVALID_RECORDER_CHAN")
        if first < 1 or count < 1:
            raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"offset {first}, number {count}")
    else:
        first, count = 1, rec.n
        tables = [t for t in range(1, N_RECORD_TABLES + 1) if rec.config[t - 1][1] != 0]
    last = first + count - 1
    if last > m.record_points or count == 0 or (last > rec.n and not rec.active):
        raise GCSFault("PI_CNTR_NOT_ENOUGH_RECORDED_DATA",
                       f"points {first}..{last} asked, {rec.n} recorded" + ("" if rec.active else ", not recording"))
    return _stream(m, tables, first, count)


def drr_header(m, tables, count) -> str:
    """the GCS data header of a DRR? answer (every line ends with a space: more follows)"""
    rec = m.recorder
    rows = ["# REM piezostage virtual GCS controller (digital twin)", "# VERSION = 1", "# TYPE = 1",
            "# SEPARATOR = 32", f"# DIM = {len(tables)}", f"# SAMPLE_TIME = {number(rec.rate * m.dt)}",
            f"# NDATA = {count}"]
    for c, t in enumerate(tables):
        src, opt = rec.config[t - 1]
        unit = RECORD_UNITS[opt]
        rows.append(f"# NAME{c} = {RECORD_OPTIONS[opt]} {src}" + (f" [{unit}]" if unit else ""))
    rows.append("# END_HEADER")
    return "".join(r + " \n" for r in rows)


def _stream(m, tables, first, count) -> Iterator[bytes]:
    """DRR?: the header, then the rows as they are recorded (the server sends each chunk; in
    lockstep the controller runs until the rows exist). A recording restarted meanwhile ends the
    stream early (the client sees too few rows and error 77)."""
    rec = m.recorder
    gen = rec.generation
    yield drr_header(m, tables, count).encode("latin-1")
    sent = 0
    while sent < count:
        with m.lock:
            m.sync()
            if rec.generation != gen or (rec.n < first + sent and not rec.active):
                raise GCSFault("PI_CNTR_NOT_ENOUGH_RECORDED_DATA", "the recording was restarted or stopped")
            avail = min(rec.n - (first - 1) - sent, count - sent, 4096)
            rows = m.record_rows(tables, first + sent, avail) if avail > 0 else None
        if rows is None:
            if m.lockstep:  # run until the next chunk of rows exists
                need = first - 1 + sent + min(count - sent, 4096)
                m.wait_until(lambda: rec.n >= need or not rec.active or rec.generation != gen,
                             step=max(1, (need - rec.n) * rec.rate))
            else:
                with m.changed:
                    m.changed.wait(0.05)
            continue
        sent += avail
        text = " \n".join(" ".join(map(number, r)) for r in rows)
        yield (text + (" \n" if sent < count else "\n")).encode("latin-1")
