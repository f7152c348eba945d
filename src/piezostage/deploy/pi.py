"""PI controllers through PIPython: identification records and learning trials from the wave
generator and the data recorder, with no hand export.

A *trial* plays a signal on one axis and records it, all inside the controller's own servo clock:

1. open loop (a signal in V): servo off, the first voltage set (``SVA``); closed loop (a signal
   in m): servo on, a move to the first target (``MOV``) and a wait until on target (``ONT?``);
2. the signal, sampled at the servo rate, goes into a wave table (``WAV ... PNT`` in bunches),
   the table to the axis's wave generator (``WSL``) with its number of cycles (``WGC``);
3. the data recorder records the target, the reading and the piezo voltage of the axis (``DRC``
   options 1, 2, 7) every servo cycle (``RTR 1``), triggered by the generator's start (``DRT 0 0``);
4. ``WGO`` starts both in the same servo cycle; the trial waits until the generator stops (``#9``),
   reads the record (``DRR?``) with its sample time, and stops the generator (``WGO 0``) whatever
   happened, so the stage is never left playing a wave: after a lost connection over a new one (when
   the stage opened it from a URL); an error that stops a trial says whether the generator stopped.

PIPython (``pip install "piezostage[pi]"``; PI's library, under PI's licence) checks ``ERR?``
after every command; a controller error becomes :class:`PIError` (with PI's number and text and
the command that failed), no answer within ``timeout`` a :class:`PITimeoutError`, a broken
connection a :class:`PIConnectionError`. Without PIPython this module imports; opening a connection
then says how to install it.

``piezostage serve-gcs`` is a virtual controller to develop against (the digital twin behind the
same commands); ``piezostage identify --device pi://HOST:PORT`` identifies a model through this module.
"""

from __future__ import annotations

import math
import re
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validation import finite_array, integer, real
from ..errors import ParameterError
from .base import DeployError

__all__ = ["PIStage", "TrialRecord", "PIError", "PITimeoutError", "PIConnectionError", "connect", "close_device",
           "parse_url",
           "excitation_signal", "identification_record", "DEFAULT_PORT", "SERVO_TIME_PARAMETER"]

DEFAULT_PORT = 50000
"""PI's TCP port for GCS"""
SERVO_TIME_PARAMETER = 0x0E000200
"""GCS parameter: servo update time [s]"""
#: record options used by a trial (PI's numbers)
_TARGET, _ACTUAL, _VOLTAGE = 1, 2, 7


class PIError(DeployError):
    """The controller reported a GCS error: ``code`` (PI's number), ``command`` (what was sent)."""

    def __init__(self, message: str, *, code: int | None = None, command: str = ""):
        super().__init__(message)
        self.code = code
        self.command = command


class PITimeoutError(PIError, TimeoutError):
    """The controller did not answer within the time-out."""


class PIConnectionError(PIError, ConnectionError):
    """No connection to the controller, or the connection was lost."""


# -- connecting ------------------------------------------------------------------------------------
_URL = re.compile(r"^pi://(?P<host>\[[0-9a-fA-F:.]+\]|[^:/\s]+)(?::(?P<port>\d+))?/?$")


def parse_url(url: str) -> tuple[str, int]:
    """``pi://HOST[:PORT]`` -> (host, port); the port defaults to PI's 50000"""
    m = _URL.match(str(url).strip())
    if not m:
        raise ParameterError(f"device must be pi://HOST[:PORT] (e.g. pi://192.168.0.10:50000), got {url!r}")
    port = int(m.group("port") or DEFAULT_PORT)
    if not 1 <= port <= 65535:
        raise ParameterError(f"device {url!r}: port must be within 1..65535, got {port}")
    return m.group("host").strip("[]"), port


def _pipython():
    try:
        import pipython
        from pipython.pidevice.interfaces.pisocket import PISocket
    except ImportError as exc:
        raise DeployError("talking to a PI controller needs PIPython, PI's Python library: "
                          "pip install 'piezostage[pi]' (or pip install pipython)") from exc
    return pipython, PISocket


def connect(url: str, *, timeout: float = 10.0):
    """open a PIPython ``GCSDevice`` on ``pi://HOST[:PORT]`` (TCP); ``timeout`` [s] for the connection
    and for every answer"""
    host, port = parse_url(url)
    timeout = real("timeout", timeout, positive=True)
    pipython, PISocket = _pipython()
    try:  # a quick probe: PISocket itself connects without a time-out
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise PIConnectionError(f"{url}: no controller answers ({exc.strerror or exc}); check that it is on, "
                                f"the address and the port") from None
    try:
        gateway = PISocket(host, port)
        gateway.settimeout(int(timeout * 1000))
        return pipython.GCSDevice(gateway=gateway)
    except OSError as exc:
        raise PIConnectionError(f"{url}: connection failed: {exc}") from None
    except pipython.GCSError as exc:
        raise PIConnectionError(f"{url}: the controller did not complete the GCS handshake: {exc}") from None


def close_device(device) -> None:
    """close a PIPython device and its connection, once: PIPython's ``GCSDevice`` also leaves a
    callback in a list shared by every connection (which a later connection would call on this
    closed one) and closes its socket again when garbage-collected (which fails noisily)"""
    cleanup = getattr(device, "_cleanup", None) or device.close
    try:
        cleanup()   # GCSDevice: unregister the callback, then close
    except Exception:  # noqa: BLE001 - closing a dead connection
        pass
    if hasattr(device, "__dict__"):
        device.__dict__["_cleanup"] = lambda: None


# -- the record of a trial -------------------------------------------------------------------------
@dataclass(frozen=True)
class TrialRecord:
    """One trial as the controller's data recorder saw it; SI units, one sample per recorder period.

    ``t`` [s] from the generator's start; ``r`` the servo's target [m] (in open loop: the target
    it holds); ``y`` the reading [m]; ``u`` the piezo voltage [V]; ``command`` the signal played,
    per sample (V in open loop, m in closed loop); ``fs`` the recorder's rate [Hz].
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    command: np.ndarray
    fs: float
    closed_loop: bool
    axis: str
    cycles: int
    source: str = ""
    header: dict = field(default_factory=dict)
    raw: np.ndarray | None = None
    """(n, 3) the record as the controller sent it: target [um], reading [um], voltage [V]"""

    @property
    def n(self) -> int:
        """samples"""
        return int(self.t.shape[0])

    @property
    def dt(self) -> float:
        """sample time [s]"""
        return 1.0 / self.fs

    @property
    def error(self) -> np.ndarray:
        """tracking error y - r [m]"""
        return self.y - self.r

    def to_record(self):
        """the identification :class:`~piezostage.identification.data.Record` (input u [V], output y [m])"""
        from ..identification.data import Record

        return Record(u=self.u.copy(), y=self.y.copy(), dt=self.dt, t0=0.0, source=self.source,
                      input_name=f"piezo voltage of channel {self.axis}",
                      output_name=f"actual position of axis {self.axis}", input_unit="V", output_unit="um",
                      time_source="the data recorder's sample time")

    def save(self, path) -> Path:
        """write the record as PI data-recorder text (columns t_s, r_um, y_um, u_V; atomic), which
        ``piezostage identify REC --input u_V --output y_um --output-unit um`` reads"""
        from .. import io as pio

        rows = ["# REM piezostage trial record" + (f" from {self.source}" if self.source else ""),
                f"# AXIS = {self.axis}", f"# CLOSED_LOOP = {int(self.closed_loop)}", f"# CYCLES = {self.cycles}",
                "# SEPARATOR = 32", "# DIM = 4", f"# SAMPLE_TIME = {self.dt!r}", f"# NDATA = {self.n}",
                "# NAME0 = t_s", "# NAME1 = r_um", "# NAME2 = y_um", "# NAME3 = u_V", "# END_HEADER"]
        raw = self.raw if self.raw is not None else np.column_stack([self.r * 1e6, self.y * 1e6, self.u])
        cols = np.column_stack([self.t, raw])  # the controller's own numbers: reading back gives r, y, u again
        body = "\n".join(" ".join(repr(float(v)) for v in row) for row in cols)
        return pio.atomic_write_text(path, "\n".join(rows) + "\n" + body + "\n")


# -- the trial interface ---------------------------------------------------------------------------
class PIStage:
    """One axis of a PI controller, driven trial by trial through its wave generator and data recorder.

    Parameters
    ----------
    device : str or GCSDevice
        ``pi://HOST[:PORT]`` (a connection is opened and closed by this object) or a connected
        PIPython device (left open).
    axis : str
        the controller's axis name (``"1"`` on PI's digital multi-axis piezo controllers).
    generator, wave_table : int or None
        wave generator and wave table (default: the axis number, as wave generator n drives axis n).
    record_tables : (int, int, int)
        the data recorder tables for the target, the reading and the voltage.
    voltage_channel : str or None
        output channel whose piezo voltage is recorded (default: the axis name).
    cycles : int
        default number of cycles a trial plays its signal.
    lead_in : float
        default time [s] the first value of a one-cycle trial is held, recorded and dropped before the
        signal (lets the stage settle after the move to the start value).
    timeout : float
        [s] for a connection and for every answer; a trial waits its own length on top of it.
    bunch : int
        wave points per ``WAV`` line.
    fs : float or None
        servo rate [Hz], for controllers that do not report their servo update time (parameter 0x0E000200).
    """

    def __init__(self, device, *, axis: str = "1", generator: int | None = None, wave_table: int | None = None,
                 record_tables=(1, 2, 3), voltage_channel: str | None = None, cycles: int = 1, lead_in: float = 0.0,
                 timeout: float = 10.0, bunch: int = 1000, fs: float | None = None):
        self.axis = str(axis)
        self.timeout = real("timeout", timeout, positive=True)
        default = int(self.axis) if self.axis.isdigit() else 1
        self.generator = integer("generator", default if generator is None else generator, low=1)
        self.wave_table = integer("wave_table", self.generator if wave_table is None else wave_table, low=1)
        tables = tuple(integer("record_tables", t, low=1) for t in record_tables)
        if len(tables) != 3 or len(set(tables)) != 3:
            raise ParameterError(f"record_tables must be three different table numbers, got {record_tables!r}")
        self.record_tables = tables
        self.voltage_channel = self.axis if voltage_channel is None else str(voltage_channel)
        self.cycles = integer("cycles", cycles, low=1)
        self.lead_in = real("lead_in", lead_in, nonnegative=True)
        self.bunch = integer("bunch", bunch, low=1, high=100_000)
        self._fs = None if fs is None else real("fs", fs, positive=True)
        if isinstance(device, str):
            self.url = device
            self.device = connect(device, timeout=self.timeout)
            self._owned = True
        else:
            self.url = f"PIPython device on {getattr(getattr(device, 'gcsdevice', device), 'dll', '?')}"
            self.device = device
            self._owned = False
        self._errcheck = getattr(self.device, "errcheck", True)
        self.device.errcheck = True   # ERR? after every command, whatever the caller's device had set
        from pipython.pidevice.pierror_base import PIErrorBase  # GCSError and GCS30Error derive from it

        self._GCSError = PIErrorBase
        try:
            self.identity = self._call("*IDN?", self.device.qIDN).strip()
            axes = self._call("SAI?", self.device.qSAI)
            if self.axis not in axes:
                raise PIError(f"{self.url}: the controller has no axis {self.axis!r}; its axes are {', '.join(axes)}")
            if self._fs is None:
                self._fs = 1.0 / self._servo_time()
        except BaseException:
            self.close()
            raise

    # -- plumbing -------------------------------------------------------------------------------
    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except self._GCSError as exc:
            raise self._translate(exc, what) from None
        except (OSError, EOFError) as exc:
            raise PIConnectionError(f"{self.url}: connection lost during {what}: {exc}", command=what) from None

    def _translate(self, exc, what: str) -> PIError:
        code = int(exc.val) if isinstance(getattr(exc, "val", None), int) else None
        if code == -7:  # PIPython's COM time-out: a silent controller, or a closed connection
            if self._closed_by_peer():
                return PIConnectionError(f"{self.url}: the controller closed the connection during {what}",
                                         code=code, command=what)
            return PITimeoutError(f"{self.url}: no answer to {what} within {self.timeout:g} s", code=code, command=what)
        if code is not None and code < 0:
            return PIConnectionError(f"{self.url}: communication failed during {what}: {exc}", code=code, command=what)
        return PIError(f"{self.url}: the controller refused {what}: GCS error {code} ({exc})", code=code, command=what)

    def _closed_by_peer(self) -> bool:
        sock = getattr(getattr(self.device, "gcsdevice", self.device), "dll", None)
        sock = getattr(sock, "_socket", None)
        if sock is None:
            return False
        try:
            return sock.recv(1, socket.MSG_PEEK | getattr(socket, "MSG_DONTWAIT", 0)) == b""  # PIPython: non-blocking
        except BlockingIOError:
            return False
        except OSError:
            return True

    def _servo_time(self) -> float:
        if self.device.HasqSPA():
            try:
                v = self.device.qSPA(self.axis, SERVO_TIME_PARAMETER)[self.axis][SERVO_TIME_PARAMETER]
                v = float(v)
                if math.isfinite(v) and v > 0:
                    return v
            except self._GCSError:
                self._call("ERR?", self.device.qERR)
        raise DeployError(f"{self.url}: the controller does not report its servo update time "
                          f"(parameter 0x{SERVO_TIME_PARAMETER:08X}); pass fs= (the servo rate in Hz)")

    def close(self) -> None:
        """stop the wave generator; close the connection if this object opened it"""
        dev = getattr(self, "device", None)
        if dev is None:
            return
        try:
            self.stop()
        except DeployError:
            pass
        if self._owned:
            close_device(dev)
        else:
            dev.errcheck = self._errcheck
        self.device = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @property
    def fs(self) -> float:
        """servo rate [Hz] (a wave table point and a record point every servo cycle)"""
        return self._fs

    # -- single commands (SI units) ---------------------------------------------------------------
    def check_error(self) -> None:
        """raise :class:`PIError` if the controller holds an error (``ERR?``, which clears it)"""
        code = self._call("ERR?", self.device.qERR)
        if code:
            from pipython import GCSError

            raise PIError(f"{self.url}: the controller reports GCS error {code} "
                          f"({GCSError.translate_error(code)})", code=code, command="ERR?")

    def servo(self, on: bool) -> None:
        """servo on (closed loop) or off (open loop)"""
        self._call(f"SVO {self.axis} {int(bool(on))}", self.device.SVO, self.axis, bool(on))

    @property
    def servo_on(self) -> bool:
        return bool(self._call("SVO?", self.device.qSVO, self.axis)[self.axis])

    def position(self) -> float:
        """the reading [m]"""
        return float(self._call("POS?", self.device.qPOS, self.axis)[self.axis]) * 1e-6

    def move(self, position: float, *, wait: bool = True) -> None:
        """move to ``position`` [m] (servo on) and, with ``wait``, until on target"""
        um = real("position", position) * 1e6
        self._call(f"MOV {self.axis} {um:.12g}", self.device.MOV, self.axis, um)
        if wait:
            self.wait_on_target()

    def wait_on_target(self, timeout: float | None = None) -> None:
        """poll ``ONT?`` until the axis is on target (at most ``timeout`` s, default ``self.timeout``)"""
        wait = self.timeout if timeout is None else real("timeout", timeout, positive=True)
        end = time.monotonic() + wait
        while not self._call("ONT?", self.device.qONT, self.axis)[self.axis]:
            if time.monotonic() > end:
                raise PITimeoutError(f"{self.url}: axis {self.axis} not on target within {wait:g} s", command="ONT?")
            time.sleep(0.01)

    def set_voltage(self, volts: float) -> None:
        """open-loop value [V] (servo off)"""
        v = real("volts", volts)
        self._call(f"SVA {self.axis} {v:.12g}", self.device.SVA, self.axis, v)

    def upload(self, points) -> None:
        """the wave table point by point (controller units: um in closed loop, V in open loop)"""
        pts = finite_array("points", points, ndim=1)
        if pts.size == 0:
            raise ParameterError("points must not be empty")
        for lo in range(0, pts.size, self.bunch):
            chunk = [float(v) for v in pts[lo:lo + self.bunch]]
            self._call(f"WAV {self.wave_table} PNT (points {lo + 1}..{lo + len(chunk)})", self.device.WAV_PNT,
                       self.wave_table, lo + 1, len(chunk), "&" if lo else "X", chunk)

    def upload_line(self, start: float, stop: float, n_points: int, *, segment: int | None = None,
                    speed_up_down: int = 0, append: bool = False) -> None:
        """a straight segment (``WAV LIN``, controller units) from ``start`` to ``stop`` over ``n_points``
        points, with ``speed_up_down`` points of smooth acceleration at either end"""
        n = integer("n_points", n_points, low=2)
        seg = n if segment is None else integer("segment", segment, low=n)
        self._call(f"WAV {self.wave_table} LIN", self.device.WAV_LIN, self.wave_table, 0, n,
                   "&" if append else "X", integer("speed_up_down", speed_up_down, low=0),
                   float(stop) - float(start), float(start), seg)

    def select(self, cycles: int = 1) -> None:
        """connect the wave table to the wave generator and set its cycles (0: until stopped)"""
        c = integer("cycles", cycles, low=0)
        self._call(f"WSL {self.generator} {self.wave_table}", self.device.WSL, self.generator, self.wave_table)
        self._call(f"WGC {self.generator} {c}", self.device.WGC, self.generator, c)

    def start(self, cycles: int = 1) -> None:
        """connect the wave table, set the cycles (0: until stopped) and start the wave generator"""
        self.select(cycles)
        self._call(f"WGO {self.generator} 1", self.device.WGO, self.generator, 1)

    def stop(self) -> None:
        """stop the wave generator (the axis holds its last output)"""
        self._call(f"WGO {self.generator} 0", self.device.WGO, self.generator, 0)

    def running(self) -> bool:
        """True while the wave generator plays"""
        if self.device.HasIsGeneratorRunning():
            return bool(self._call("#9", self.device.IsGeneratorRunning, self.generator)[self.generator])
        return bool(self._call("WGO?", self.device.qWGO, self.generator)[self.generator])

    def configure_recorder(self, rate: int = 1) -> None:
        """record target, reading and voltage of the axis every ``rate`` servo cycles from the next
        wave generator start"""
        t1, t2, t3 = self.record_tables
        self._call("DRC", self.device.DRC, [t1, t2, t3], [self.axis, self.axis, self.voltage_channel],
                   [_TARGET, _ACTUAL, _VOLTAGE])
        if self.device.HasRTR():
            self._call("RTR", self.device.RTR, integer("rate", rate, low=1))
        self._call("DRT 0 0", self.device.DRT, 0, 0, "0")

    def read_record(self, n: int, *, timeout: float | None = None) -> tuple[dict, np.ndarray]:
        """the last recording's first ``n`` points of the three tables -> (header, (n, 3) array)"""
        n = integer("n", n, low=1)
        header = self._call(f"DRR? 1 {n}", self.device.qDRR, list(self.record_tables), 1, n)
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            try:
                state = self.device.bufstate
            except self._GCSError as exc:
                raise self._translate(exc, "DRR? (reading the data)") from None
            if state is True:
                break
            if time.monotonic() > end:
                raise PITimeoutError(f"{self.url}: the record data did not arrive within the time-out", command="DRR?")
            time.sleep(0.01)
        data = np.asarray(self.device.bufdata, dtype=float)
        if data.shape != (3, n):
            raise PIError(f"{self.url}: DRR? returned {data.shape} values, expected 3 tables of {n}", command="DRR?")
        return dict(header), data.T

    # -- trials -----------------------------------------------------------------------------------
    def run_trial(self, signal, *, duration: float | None = None, cycles: int | None = None,
                  unit: str | None = None, lead_in: float | None = None) -> TrialRecord:
        """Play ``signal`` on the axis and return what the data recorder saw (see the module docstring).

        ``signal``: a :class:`~piezostage.signals.Signal` (its ``unit`` "V" plays it open loop, "m"
        closed loop) or a 1-D array of samples at the servo rate (give ``unit``). ``duration`` [s] of
        one cycle: default the array's length or the signal's period (``Sines``). The signal plays
        ``cycles`` times (default ``self.cycles``); a one-cycle trial first holds the start value for
        ``lead_in`` s (default ``self.lead_in``), which the record drops.
        """
        cyc = self.cycles if cycles is None else integer("cycles", cycles, low=1)
        lead = self.lead_in if lead_in is None else real("lead_in", lead_in, nonnegative=True)
        if lead > 0 and cyc > 1:
            raise ParameterError("lead_in applies to one-cycle trials; with cycles > 1 let the first cycles settle")
        values, unit = _samples(signal, self.fs, duration, unit)
        closed = unit == "m"
        points = values * 1e6 if closed else values
        n_lead = int(round(lead * self.fs))
        table = np.concatenate([np.full(n_lead, points[0]), points])
        n_total = n_lead + cyc * points.size
        try:
            self.stop()
            if self.servo_on != closed:
                self.servo(closed)
            if closed:
                self.move(values[0])
            else:
                self.set_voltage(points[0])
            self.upload(table)
            self.configure_recorder()
            self.start(cyc)
            self._wait_generator(n_total / self.fs)
            header, data = self.read_record(n_total)
        except (PITimeoutError, PIConnectionError) as exc:
            raise type(exc)(f"{exc}; {self._ensure_stopped()}", code=exc.code, command=exc.command) from None
        except BaseException:
            self._ensure_stopped()
            raise
        self._ensure_stopped()
        dt = _sample_time(header, self.fs, self.url)
        data = data[n_lead:]
        n = data.shape[0]
        return TrialRecord(t=np.arange(n) * dt, r=data[:, 0] * 1e-6, y=data[:, 1] * 1e-6, u=data[:, 2].copy(),
                           command=np.tile(values, cyc), fs=1.0 / dt, closed_loop=closed, axis=self.axis,
                           cycles=cyc, source=f"{self.url} ({self.identity})", header=header, raw=data)

    def upload_feedforward(self, reference, feedforward, *, cycles: int = 0, start: bool = False,
                           period: float | None = None) -> np.ndarray:
        """Put a learned feedforward on the controller: one period of ``reference`` plus
        ``feedforward`` (a :class:`~piezostage.learning.Feedforward` learned at this servo rate, e.g.
        by :func:`~piezostage.learning.learn` with this stage as the target) goes into the axis's wave
        table, connected to its wave generator with ``cycles`` (0: until stopped); the servo is
        switched on and the axis moved to the first point. ``start``: start the generator now
        (otherwise :meth:`start` or the user's own ``WGO`` does). Returns the points [m]."""
        from ..learning.feedforward import Feedforward

        if not isinstance(feedforward, Feedforward):
            raise ParameterError(f"feedforward must be a piezostage.learning.Feedforward, got {type(feedforward).__name__}")
        if abs(feedforward.fs - self.fs) > 1e-9 * self.fs:
            raise ParameterError(f"the feedforward was learned at {feedforward.fs:g} Hz, this controller's servo "
                                 f"runs at {self.fs:g} Hz")
        values = feedforward.applied(reference, period)
        c = integer("cycles", cycles, low=0)
        self.stop()
        if not self.servo_on:
            self.servo(True)
        self.move(values[0])
        self.upload(values * 1e6)
        if start:
            self.start(c)
        else:
            self.select(c)
        return values

    def _ensure_stopped(self) -> str:
        """stop the wave generator after a trial, over a new connection if this stage opened the lost
        one (which then replaces it); what happened, for an error message"""
        try:
            self.stop()
            return "the wave generator was stopped"
        except PIConnectionError:
            pass
        except DeployError as exc:
            return f"stopping the wave generator failed too ({exc}): stop it (WGO {self.generator} 0)"
        if not self._owned:
            return (f"the wave generator could not be stopped: reconnect and stop it (WGO {self.generator} 0)")
        close_device(self.device)
        try:
            self.device = connect(self.url, timeout=self.timeout)
            self.stop()
        except DeployError as exc:
            return f"the wave generator could not be stopped ({exc}): stop it (WGO {self.generator} 0)"
        return "the wave generator was stopped over a new connection"

    def _wait_generator(self, length: float) -> None:
        end = time.monotonic() + length + self.timeout
        while self.running():
            if time.monotonic() > end:
                raise PITimeoutError(f"{self.url}: the wave generator still runs {self.timeout:g} s after the "
                                     f"trial's {length:g} s", command="#9")
            time.sleep(min(0.05, max(0.001, length / 50)))


def _sample_time(header: dict, fs: float, url: str) -> float:
    st = header.get("SAMPLE_TIME")
    try:
        dt = float(st)
    except (TypeError, ValueError):
        raise PIError(f"{url}: the DRR? header has no SAMPLE_TIME (got {st!r})", command="DRR?") from None
    if not (math.isfinite(dt) and dt > 0) or abs(dt * fs - 1.0) > 1e-6:
        raise PIError(f"{url}: the data recorder samples every {dt!r} s, the servo runs at {fs:g} Hz: "
                      "the record would not align with the wave table (RTR must be 1)", command="DRR?")
    return dt


def _samples(signal, fs: float, duration, unit) -> tuple[np.ndarray, str]:
    """the signal sampled at the servo rate over one cycle (SI) and its unit ("V" or "m")"""
    from ..signals.base import Signal

    if isinstance(signal, Signal):
        u = unit or getattr(signal, "unit", "")
        if duration is None:
            duration = _period(signal)
            if duration is None:
                raise ParameterError("give duration= (the signal has no period to play)")
        n = int(round(real("duration", duration, positive=True) * fs))
        if n < 2:
            raise ParameterError(f"duration {duration!r} s is less than two servo cycles at {fs:g} Hz")
        values = np.asarray(signal(np.arange(n) / fs), dtype=float)
    else:
        values = finite_array("signal", signal, ndim=1)
        u = unit
        if duration is not None and int(round(duration * fs)) != values.size:
            raise ParameterError(f"signal has {values.size} samples but duration {duration!r} s at {fs:g} Hz is "
                                 f"{int(round(duration * fs))}")
        if values.size < 2:
            raise ParameterError("signal needs at least two samples")
    if u not in ("V", "m"):
        raise ParameterError(f"unit must be 'V' (open loop, piezo voltage) or 'm' (closed loop, position), got {u!r}")
    if not np.all(np.isfinite(values)):
        raise ParameterError("the signal is not finite over the trial")
    return values, u


def _period(signal) -> float | None:
    """the common period [s] of a sum of sines (None when there is none below 100 s)"""
    f = np.asarray(getattr(signal, "frequencies", []), dtype=float)
    f = f[f > 0]
    if f.size == 0:
        return None
    micro = np.round(f * 1e6).astype(np.int64)
    if np.any(np.abs(micro - f * 1e6) > 1e-3):
        return None
    period = 1e6 / float(np.gcd.reduce(micro))
    return period if period <= 100.0 else None


# -- identification through a controller ------------------------------------------------------------
_EXCITATIONS = {"paper-multi": ("paper-multi", 0.5), "paper-sine": ("paper-sine", 0.4),
                "seed-multi": ("paper-multi", 0.5), "seed-sine": ("paper-sine", 0.4)}  # seed-*: old names, still read
_MULTISINE = {"f_min": 1.0, "f_max": 1000.0, "rms": 0.6, "offset": 3.0, "period": 1.0, "seed": 0}


def excitation_signal(spec: str) -> tuple[object, float]:
    """``paper-multi``, ``paper-sine`` or ``multisine[:f_min=1,f_max=1000,rms=0.6,offset=3,period=1,seed=0]``,
    each with an optional ``scale=K`` (volts times K, e.g. 20 for a controller whose voltage is the
    piezo voltage behind the paper's x20 amplifier) -> (voltage Signal, default duration [s])"""
    from ..signals import EXCITATIONS, multisine

    name, _, rest = str(spec).strip().partition(":")
    opts: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, val = item.partition("=")
        try:
            opts[key.strip()] = float(val)
        except ValueError:
            raise ParameterError(f"excitation {spec!r}: {item!r} is not KEY=NUMBER") from None
        if not eq:
            raise ParameterError(f"excitation {spec!r}: {item!r} is not KEY=NUMBER")
    scale = opts.pop("scale", 1.0)
    if name in _EXCITATIONS:
        if opts:
            raise ParameterError(f"excitation {name}: unknown option(s) {', '.join(opts)} (only scale=)")
        key, dur = _EXCITATIONS[name]
        sig = EXCITATIONS[key]()
    elif name == "multisine":
        unknown = set(opts) - set(_MULTISINE)
        if unknown:
            raise ParameterError(f"excitation multisine: unknown option(s) {', '.join(sorted(unknown))}; "
                                 f"known: {', '.join(_MULTISINE)}, scale")
        o = {**_MULTISINE, **opts}
        sig = multisine(f_min=o["f_min"], f_max=o["f_max"], rms=o["rms"], period=o["period"], offset=o["offset"],
                        seed=int(o["seed"]), unit="V")
        dur = o["period"]
    else:
        raise ParameterError(f"unknown excitation {spec!r}; use paper-multi, paper-sine or multisine[:KEY=VALUE,...]")
    if scale != 1.0:
        sig = sig * real("scale", scale, positive=True)
    return sig, dur


def identification_record(url: str, *, axis: str = "1", excitation: str = "paper-multi",
                          duration: float | None = None, save=None, timeout: float = 10.0):
    """Play an identification excitation open loop on ``axis`` of the controller at ``url`` and
    return the :class:`~piezostage.identification.data.Record` (piezo voltage -> reading); ``save``
    writes the trial record as well (PI data-recorder text)."""
    sig, default = excitation_signal(excitation)
    with PIStage(url, axis=axis, timeout=timeout) as stage:
        trial = stage.run_trial(sig, duration=default if duration is None else duration)
    if save is not None:
        trial.save(save)
    return trial.to_record()
