"""Records for identification: loaders for CSV, NPZ, MAT and PI data-recorder text files.

A record is a set of named columns of one length. :func:`read_table` reads every column of a file
(keys and columns that are never selected are ignored, so they may hold anything), and
:func:`load_record` picks the input, output and time base, converts the output to metres and checks
everything a fit relies on. Every complaint names the file, the column and the row.

Formats
-------
* CSV (``.csv``, ``.txt``, ``.dat``): column names on the first line (after any ``#`` comment
  lines), one sample per line; comma, semicolon, tab or whitespace separated.
* NPZ: one 1-D array per key; a scalar key ``fs`` [Hz] (or ``dt`` [s]) gives the sampling rate.
* MAT (``scipy.io.loadmat``): one vector per variable (row or column); scalar ``fs``/``dt`` as NPZ.
* PI data recorder (text whose first line starts with ``#`` and whose first row after them holds
  numbers): header lines ``# KEY = VALUE`` with
  ``# SAMPLE_TIME = <s>`` and channel names ``# NAME0 = ...``, ``# NAME1 = ...``, then whitespace
  separated rows. A channel can be selected by its name, ``NAME0``, ``col0`` or ``0``.

Time base: a time column named ``t``, ``t_s``, ``time`` or ``time_s`` (or the one given as
``time=``), the file's own sampling rate (NPZ/MAT ``fs``, PI ``SAMPLE_TIME``) or ``fs=``. When more
than one is present they must agree to 0.1 %.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validation import real
from ..errors import DataError

__all__ = ["Record", "read_table", "load_record", "OUTPUT_UNITS", "INPUT_UNITS", "TIME_COLUMNS",
           "count_cycles", "check_cycles"]

#: output units accepted, with their factor to metres
OUTPUT_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "nm": 1e-9}
#: input units accepted (no conversion: V for voltage-driven stages, N for force-driven systems)
INPUT_UNITS = ("V", "N")
#: names recognised as the time column [s], in order of preference
TIME_COLUMNS = ("t", "t_s", "time", "time_s")
#: relative tolerance on the agreement of two time bases
FS_TOLERANCE = 1e-3
#: relative tolerance on one step of a time column
STEP_TOLERANCE = 1e-2
#: the largest input magnitude a record may hold [V or N]: beyond it, a column or unit is wrong
MAX_INPUT = 1e6
#: the largest output magnitude a record may hold [m]: no positioning stage travels a kilometre
MAX_OUTPUT_M = 1e3


def _check_magnitude(path, name: str, v: np.ndarray, limit: float, unit: str, hint: str) -> None:
    """refuse a column whose values no stage can have (the wrong column or unit): the fit would
    overflow or lose every digit"""
    i = int(np.argmax(np.abs(v)))
    if abs(v[i]) > limit:
        raise DataError(f"{path}: column {name!r} reaches {float(v[i]):.4g} {unit} (sample {i}); a stage record stays "
                        f"within +-{limit:g} {unit}: check the column and {hint}")


@dataclass(frozen=True)
class Table:
    """raw content of a record file: column name -> values (strings for text files)"""

    path: str
    kind: str                      # "csv", "npz", "mat", "pi"
    columns: dict                  # name -> np.ndarray (float) or list[str]
    fs: float | None = None        # sampling rate stated by the file itself [Hz]
    fs_source: str = ""
    first_line: int = 2            # file line of the first data row (text files)
    aliases: dict = field(default_factory=dict)

    def names(self) -> list[str]:
        return list(self.columns)

    def resolve(self, name: str) -> str | None:
        if name in self.columns:
            return name
        if name in self.aliases:
            return self.aliases[name]
        low = {k.lower(): k for k in self.columns}
        return low.get(name.lower())


def _numeric(table: Table, name: str) -> np.ndarray:
    """column ``name`` as float64, with the offending row named when a value is not a number or not finite"""
    raw = table.columns[name]
    where = (lambda i: f"row {i + 1} (line {table.first_line + i})") if table.kind in ("csv", "pi") else \
        (lambda i: f"sample {i} (0-based)")
    if isinstance(raw, list):
        try:
            arr = np.array(raw, dtype=np.float64)
        except (TypeError, ValueError):
            for i, v in enumerate(raw):
                try:
                    float(v)
                except (TypeError, ValueError):
                    raise DataError(f"{table.path}: column {name!r} is not numeric at {where(i)}: {v!r}") from None
            raise DataError(f"{table.path}: column {name!r} is not numeric") from None
    else:
        arr = np.asarray(raw)
        if arr.dtype.kind not in "biuf":
            raise DataError(f"{table.path}: column {name!r} is not numeric (dtype {arr.dtype})")
        arr = arr.astype(np.float64)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{table.path}: column {name!r} has a non-finite sample at {where(i)}: {arr[i]!r}"
                        + (f" ({bad.size} non-finite samples in all)" if bad.size > 1 else ""))
    return arr


# ------------------------------------------------------------------------------------------------
# readers
# ------------------------------------------------------------------------------------------------
def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig", errors="replace")
    except IsADirectoryError:
        raise DataError(f"{path}: is a folder, not a record file") from None
    except OSError as exc:
        raise DataError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None


def _split(line: str, delim: str | None) -> list[str]:
    if delim is None:
        return line.split()
    return [c.strip() for c in next(csv.reader([line], delimiter=delim))]


def _isnum(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def _csv_delimiter(header: str) -> str | None:
    """the delimiter of a CSV line: comma, semicolon or tab (None: white space)"""
    return next((d for d in (",", ";", "\t") if d in header), None)


def _read_csv(path: Path, text: str, start: int = 0) -> Table:
    """``start``: the index of the line the table starts at (after comment lines)"""
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if i >= start and ln.strip()), None)
    if first is None:
        raise DataError(f"{path}: the file is empty")
    header = lines[first]
    delim = _csv_delimiter(header)
    names = _split(header, delim)
    if not names or any(n == "" for n in names):
        raise DataError(f"{path}: the first line must name every column (header line), got {header!r}")
    if all(_isnum(n) for n in names):
        raise DataError(f"{path}: the first line must hold column names, but it holds numbers: {header!r}")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise DataError(f"{path}: duplicate column name(s) {dup} in the header")
    cols: list[list[str]] = [[] for _ in names]
    for j, ln in enumerate(lines[first + 1:]):
        if not ln.strip():
            continue
        cells = _split(ln, delim)
        if len(cells) != len(names):
            raise DataError(f"{path}: line {first + 2 + j} has {len(cells)} fields, the header names {len(names)}")
        for c, v in zip(cols, cells):
            c.append(v)
    if not cols[0]:
        raise DataError(f"{path}: no data rows after the header line")
    return Table(str(path), "csv", dict(zip(names, cols)), first_line=first + 2)


_PI_KEY = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_ ]*?)\s*[=:]\s*(.*?)\s*$")


def _read_pi(path: Path, text: str) -> Table:
    meta: dict[str, str] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines) and (lines[i].lstrip().startswith("#") or not lines[i].strip()):
        m = _PI_KEY.match(lines[i].strip())
        if m:
            meta[m.group(1).strip().upper()] = m.group(2)
        i += 1
    rows = [ln for ln in lines[i:] if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise DataError(f"{path}: PI data-recorder file has no data rows after its '#' header")
    if not any(k.startswith("NAME") for k in meta) and not all(map(_isnum, _split(rows[0], _csv_delimiter(rows[0])))):
        return _read_csv(path, text, start=i)  # not a recorder file: a CSV with '#' comment lines above its header
    sep = meta.get("SEPARATOR", "").strip()
    delim = None
    if sep.isdigit() and int(sep) not in (32, 9):
        delim = chr(int(sep))
    elif "," in rows[0] and delim is None:
        delim = ","
    width = len(_split(rows[0], delim))
    names = []
    for c in range(width):
        nm = meta.get(f"NAME{c}", "").strip() or f"col{c}"
        names.append(nm)
    seen: dict[str, int] = {}
    for c, nm in enumerate(names):  # make names unique
        if nm in seen:
            names[c] = f"{nm} ({c})"
        seen[nm] = c
    cols: list[list[str]] = [[] for _ in names]
    first = i + 1
    for j, ln in enumerate(lines[i:]):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        cells = _split(ln, delim)
        if len(cells) != width:
            raise DataError(f"{path}: line {i + 1 + j} has {len(cells)} fields, the first data row has {width}")
        for col, v in zip(cols, cells):
            col.append(v)
    aliases = {}
    for c, nm in enumerate(names):
        for a in (f"NAME{c}", f"col{c}", str(c)):
            aliases.setdefault(a, nm)
    fs = None
    src = ""
    st = meta.get("SAMPLE_TIME")
    if st is not None:
        try:
            dt = float(st.split()[0])
        except (ValueError, IndexError):
            raise DataError(f"{path}: '# SAMPLE_TIME = {st}' is not a number of seconds") from None
        if not (math.isfinite(dt) and dt > 0):
            raise DataError(f"{path}: '# SAMPLE_TIME = {st}' must be a positive number of seconds")
        fs, src = 1.0 / dt, "SAMPLE_TIME in the file header"
    return Table(str(path), "pi", dict(zip(names, cols)), fs=fs, fs_source=src, first_line=first, aliases=aliases)


def _scalar_fs(path, d: dict) -> tuple[float | None, str]:
    for key, inv in (("fs", False), ("Fs", False), ("fs_hz", False), ("dt", True), ("Ts", True), ("sample_time", True)):
        if key in d:
            a = np.asarray(d[key])
            if a.size == 1 and a.dtype.kind in "biuf":
                v = float(a.ravel()[0])
                if not (math.isfinite(v) and v > 0):
                    raise DataError(f"{path}: key {key!r} must be a positive number, got {v!r}")
                return (1.0 / v if inv else v), f"key {key!r} in the file"
    return None, ""


def _read_npz(path: Path) -> Table:
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise DataError(f"{path}: not a readable NPZ file ({exc})") from None
    fs, src = _scalar_fs(path, d)
    cols = {k: np.asarray(v).ravel() for k, v in d.items() if np.asarray(v).ndim >= 1 and
            (np.asarray(v).ndim == 1 or min(np.asarray(v).shape) == 1) and np.asarray(v).size > 1}
    return Table(str(path), "npz", cols, fs=fs, fs_source=src)


def _read_mat(path: Path) -> Table:
    from scipy.io import loadmat

    try:
        d = loadmat(path)
    except NotImplementedError:
        raise DataError(f"{path}: MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
    except Exception as exc:  # scipy raises various errors on garbage  # noqa: BLE001
        raise DataError(f"{path}: not a readable MAT file ({exc})") from None
    d = {k: v for k, v in d.items() if not k.startswith("__")}
    fs, src = _scalar_fs(path, d)
    cols = {}
    for k, v in d.items():
        a = np.asarray(v)
        if a.dtype.kind in "biuf" and a.ndim <= 2 and a.size > 1 and min(a.shape) == 1:
            cols[k] = a.ravel()
    return Table(str(path), "mat", cols, fs=fs, fs_source=src)


def read_table(path) -> Table:
    """Read every column of a record file (CSV, NPZ, MAT or PI data-recorder text).

    Raises :class:`~piezostage.errors.DataError` for a missing or unreadable file.

    ``path``: the record file.
    """
    p = Path(path)
    if not p.exists():
        raise DataError(f"record file {str(p)!r} does not exist")
    if p.is_dir():
        raise DataError(f"{p}: is a folder, not a record file")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        return _read_npz(p)
    if suffix == ".mat":
        return _read_mat(p)
    if suffix not in (".csv", ".txt", ".dat", ".tsv", ""):
        raise DataError(f"{p}: unknown record format {suffix!r}; use .csv, .npz, .mat or a PI data-recorder .txt/.dat")
    with open(p, "rb") as fh:
        head = fh.read(4096)
    if b"\x00" in head:
        raise DataError(f"{p}: binary file with a text suffix; CSV and PI recorder files are text")
    text = _read_text(p)
    if text.lstrip().startswith("#"):
        return _read_pi(p, text)
    return _read_csv(p, text)


# ------------------------------------------------------------------------------------------------
# the record
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Record:
    """One identification record, SI units: input ``u`` [V or N], output ``y`` [m] (None when the
    record was loaded for prediction only), uniform time step ``dt`` [s].

    ``t0`` [s] the first sample's time; ``source`` the file; ``input_name``, ``output_name`` the columns used;
    ``input_unit``, ``output_unit`` their units as read; ``time_source``: where ``dt`` came from (a time column,
    the file's header or an option).
    """

    u: np.ndarray
    y: np.ndarray | None
    dt: float
    t0: float
    source: str
    input_name: str
    output_name: str | None
    input_unit: str
    output_unit: str
    time_source: str

    @property
    def fs(self) -> float:
        """sampling rate [Hz]"""
        return 1.0 / self.dt

    @property
    def n(self) -> int:
        """number of samples"""
        return int(self.u.shape[0])

    @property
    def t(self) -> np.ndarray:
        """sample times [s] from the record's first time stamp"""
        return self.t0 + np.arange(self.n) * self.dt


def _time_step(table: Table, tname: str) -> tuple[float, float]:
    t = _numeric(table, tname)
    if t.size < 2:
        raise DataError(f"{table.path}: time column {tname!r} needs at least 2 samples")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise DataError(f"{table.path}: time column {tname!r} is not increasing: t[{i + 1}] = {t[i + 1]!r} s follows "
                        f"t[{i}] = {t[i]!r} s (row {i + 2})")
    med = float(np.median(d))
    dev = np.abs(d - med) > STEP_TOLERANCE * med
    if np.any(dev):
        i = int(np.flatnonzero(dev)[0])
        raise DataError(f"{table.path}: time column {tname!r} is not uniform: the step before row {i + 2} is "
                        f"{d[i]:.6g} s, the median step is {med:.6g} s ({int(dev.sum())} irregular steps); "
                        "resample the record to a uniform rate first")
    step = (t[-1] - t[0]) / (t.size - 1)
    return float(step), float(t[0])


def load_record(path, *, input: str, output: str | None = None, time: str | None = None,
                fs: float | None = None, input_unit: str = "V", output_unit: str = "m") -> Record:
    """Load the ``input`` and ``output`` columns of a record file and its time base.

    Parameters
    ----------
    path : str or Path
        CSV, NPZ, MAT or PI data-recorder file (see the module docstring).
    input, output : str
        column names of the input [``input_unit``] and of the measured output [``output_unit``];
        ``output=None`` loads the input only (prediction).
    time : str or None
        name of the time column [s]; default: the first of ``t``, ``t_s``, ``time``, ``time_s`` present.
    fs : float or None
        sampling rate [Hz]; when the file also has a time base, both must agree to 0.1 %.
    input_unit : {"V", "N"}
    output_unit : {"m", "mm", "um", "nm"}
        unit of the output column; the record's ``y`` is converted to metres.
    """
    if input_unit not in INPUT_UNITS:
        raise DataError(f"input unit must be one of {', '.join(INPUT_UNITS)}, got {input_unit!r}")
    ou = "um" if output_unit in ("µm", "μm", "micron") else output_unit
    if ou not in OUTPUT_UNITS:
        raise DataError(f"output unit must be one of {', '.join(OUTPUT_UNITS)}, got {output_unit!r}")
    table = read_table(path)
    found = ", ".join(table.names()) or "(none)"

    def need(name: str, what: str) -> str:
        col = table.resolve(name)
        if col is None:
            raise DataError(f"{table.path}: no {what} column {name!r}; columns found: {found}")
        return col

    ucol = need(input, "input")
    ycol = need(output, "output") if output is not None else None
    u = _numeric(table, ucol)
    y = _numeric(table, ycol) * OUTPUT_UNITS[ou] if ycol is not None else None
    if y is not None and y.shape != u.shape:
        raise DataError(f"{table.path}: input {ucol!r} has {u.size} samples but output {ycol!r} has {y.size}")

    # time base
    if time is not None:
        tname = need(time, "time")
    else:
        tname = next((table.resolve(n) for n in TIME_COLUMNS if table.resolve(n) is not None), None)
    bases: list[tuple[float, str]] = []
    t0 = 0.0
    if tname is not None:
        tt = table.columns[tname]
        if len(tt) != u.size:
            raise DataError(f"{table.path}: time column {tname!r} has {len(tt)} samples but input {ucol!r} has {u.size}")
        step, t0 = _time_step(table, tname)
        bases.append((step, f"time column {tname!r}"))
    if table.fs is not None:
        bases.append((1.0 / table.fs, table.fs_source))
    if fs is not None:
        fs = real("fs", fs, positive=True)
        bases.append((1.0 / fs, "--fs"))
    if not bases:
        raise DataError(f"{table.path}: no time base: give --fs or a time column named {', '.join(TIME_COLUMNS)} "
                        f"(or --time COL); columns found: {found}")
    dt, src = bases[0]
    for other, osrc in bases[1:]:
        if abs(other - dt) > FS_TOLERANCE * dt:
            raise DataError(f"{table.path}: the time bases disagree: {src} gives fs = {1 / dt:.6g} Hz but {osrc} "
                            f"gives {1 / other:.6g} Hz")
    if u.size < 8:
        raise DataError(f"{table.path}: only {u.size} samples; a record needs at least 8")
    _check_magnitude(table.path, ucol, u, MAX_INPUT, input_unit, "--input-unit")
    if y is not None:
        _check_magnitude(table.path, ycol, y, MAX_OUTPUT_M, "m", f"--output-unit (now {ou})")
    return Record(u=u, y=y, dt=float(dt), t0=t0, source=str(path), input_name=ucol, output_name=ycol,
                  input_unit=input_unit, output_unit=ou, time_source=src)


# ------------------------------------------------------------------------------------------------
# record checks used by the estimators
# ------------------------------------------------------------------------------------------------
def count_cycles(u) -> float:
    """number of input periods the record shows, measured as the input's total travel sum |du|
    divided by twice its range (one period of any single-loop input travels twice its range)"""
    u = np.asarray(u, dtype=float)
    if u.size < 2:
        return 0.0
    span = float(u.max() - u.min())
    if not span > 0:
        return 0.0
    return float(np.abs(np.diff(u)).sum() / (2.0 * span))


def check_cycles(u, dt: float, *, source: str = "the record") -> None:
    """raise :class:`DataError` unless the input shows at least one full cycle (its total travel is at
    least twice its range, 2.5 % tolerance): a shorter record cannot show a hysteresis loop"""
    u = np.asarray(u, dtype=float)
    span = float(u.max() - u.min()) if u.size else 0.0
    if not span > 0:
        raise DataError(f"{source}: the input is constant; identification needs an input that moves "
                        "through at least one full cycle")
    if count_cycles(u) < 0.975:
        raise DataError(f"{source} is shorter than one period of its input ({u.size} samples, "
                        f"{u.size * dt:.4g} s): it must contain at least one full cycle (a maximum and a minimum "
                        "of the input) to show a hysteresis loop")
