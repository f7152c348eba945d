"""The virtual controller: the digital twin's three axes under a servo, with the wave generator and
the data recorder of PI's digital piezo controllers, advancing in servo cycles.

State and time
--------------
The controller counts servo cycles ``k`` at the servo's rate ``fs`` (the rate of the piezostage
controller that plays the servo, 20 kHz for the default PID). Every cycle, for each axis:

* servo on: the target r_k [um] (the MOV target, or the wave generator's output) goes to the
  servo, ``u_k = servo.step(y_k, r_k)``;
* servo off: ``u_k`` is the open-loop value [V] (SVA, or the wave generator's output);

and the twin (:class:`~piezostage.deploy.twin.TwinInterface`, the simulator's own compiled loop,
three axes with their cross-coupling) holds u_k on [t_k, t_k+1). Runs of cycles in which every axis
has the servo on (or every axis off) advance in one compiled call (:meth:`TwinInterface.run`);
mixed servo states advance cycle by cycle through the same kernels, with the same result.

A command takes effect at the cycle boundary at which it is executed. The clock runs either in
real time (a background thread keeps ``k`` at the wall-clock time since start) or in *lockstep*:
time then advances only while a client waits for a state that changes with time (``ONT?``, ``#5``,
``#9``, ``WGN?``, ``DRL?``, ``DRR?``) and only as far as that state needs (at most
:data:`WAIT_HORIZON` seconds per query), as fast as the CPU allows. The same command sequence then
gives the same numbers on every run and every machine.

Units at this boundary are PI's: positions in um, voltages in V, times in s.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..._validation import integer, real
from ...errors import ParameterError, SimulationError
from ..twin import TwinInterface
from .errors import GCSFault

log = logging.getLogger("piezostage.gcs")

__all__ = ["VirtualController", "SERVO_FAMILIES", "AXES", "RECORD_OPTIONS", "TRIGGER_SOURCES", "WAIT_HORIZON"]

AXES = ("1", "2", "3")
"""GCS axis (and output channel) names; axis n is the twin's n-th axis"""
TWIN_AXES = ("x", "y", "z")
N_GENERATORS = 3
"""wave generator n drives axis n"""
N_WAVE_TABLES = 4
N_RECORD_TABLES = 8

#: record options: number -> what is recorded (unit)
RECORD_OPTIONS = {
    0: "nothing",
    1: "commanded position of axis",      # um: the servo's target (MOV target or wave generator output)
    2: "actual position of axis",         # um: the sensor reading y_k
    3: "position error of axis",          # um: target - reading
    7: "piezo voltage of output channel",  # V: the voltage held on [t_k, t_k+1) (after DAC, delay, slew)
}
RECORD_UNITS = {0: "", 1: "um", 2: "um", 3: "um", 7: "V"}
#: data recorder trigger sources (DRT): number -> what starts the recording
TRIGGER_SOURCES = {
    0: "default: a wave generator start (WGO)",
    1: "any command that changes a position or an open-loop value (MOV, MVR, SVA, SVR, WGO)",
    2: "the next command of any kind (then the trigger returns to 0)",
    4: "immediately (at DRT)",
}
WAIT_HORIZON = 10.0
"""longest simulated time [s] one waiting query advances in lockstep"""
POLL_QUANTUM = 0.01
"""simulated time [s] a waiting query advances in lockstep when nothing it waits for can end"""
_CHUNK = 4096  # cycles per compiled call while waiting (the lock is released between chunks)


@dataclass
class _Generator:
    table: int = 0           # connected wave table (0 = none)
    cycles: int = 1          # output cycles (0 = until stopped)
    rate: int = 1            # servo cycles per wave point (WTR)
    running: bool = False
    k_start: int = 0         # servo cycle of the first output point
    n_points: int = 0        # table length when started (the table is locked while running)
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    last: float = 0.0        # last output value


@dataclass
class _Recorder:
    config: list = field(default_factory=lambda: [("1", 2), ("2", 2), ("3", 2), ("1", 1), ("2", 1),
                                                  ("3", 1), ("1", 7), ("2", 7)])
    trigger: int = 0
    rate: int = 1            # servo cycles per recorded point (RTR)
    active: bool = False     # recording now
    k_start: int = 0         # servo cycle of point 1
    n: int = 0               # points recorded
    generation: int = 0      # incremented at every (re)start: a reader streaming an old recording stops
    data: np.ndarray | None = None


class VirtualController:
    """A GCS controller whose three axes are the digital twin under a piezostage servo.

    Parameters
    ----------
    stage : Stage or None
        the plant (default :func:`~piezostage.digital_twin`); axes 1, 2, 3 are its x, y, z.
    servo : "pid", gains, or a CONTROLLER.json path
        the closed-loop controller of every axis: ``"pid"`` is piezostage's PID + feedforward
        designed for the stage's nominal model at ``fs`` (each axis its own design); gains (e.g.
        ``AISMCGains``) or a file written by ``piezostage design`` run the same design on each axis.
    fs : float or None
        servo rate [Hz] for ``servo="pid"`` (default 20 kHz); a designed controller brings its own.
    seed : int
        sensor-noise seed of the twin (the stream of ``simulate(..., seed=seed)`` over the three axes).
    lockstep : bool
        lockstep clock (see the module docstring) instead of real time.
    on_target_tolerance : float
        |target - reading| [um] within which an axis counts as on target ...
    settling_time : float
        ... for this long [s] (ONT?, #5).
    wave_points, record_points : int
        capacity of each wave table and each record table [points].
    substeps : int or None
        RK4 steps per servo cycle of the twin (default: the simulator's).
    """

    def __init__(self, stage=None, *, servo="pid", fs: float | None = None, seed: int = 0, lockstep: bool = False,
                 on_target_tolerance: float = 0.05, settling_time: float = 0.005, wave_points: int = 2 ** 17,
                 record_points: int = 2 ** 17, substeps: int | None = None):
        from ...models.twin import digital_twin
        from ...simulation.engine import _as_stage

        self.stage = digital_twin() if stage is None else _as_stage(stage)
        self.servos, self.servo_name = _servos(servo, self.stage, fs)
        self.fs = 1.0 / self.servos[0].dt
        self.dt = self.servos[0].dt
        self.seed = integer("seed", seed, low=0)
        self.lockstep = bool(lockstep)
        self.on_target_tolerance = np.full(3, real("on_target_tolerance", on_target_tolerance, positive=True))
        self.settling_time = np.full(3, real("settling_time", settling_time, nonnegative=True))
        self.wave_points = integer("wave_points", wave_points, low=16, high=2 ** 22)
        self.record_points = integer("record_points", record_points, low=16, high=2 ** 22)
        true = [self.stage.true_params(a) for a in TWIN_AXES]
        self.u_min = np.array([p.u_min for p in true])
        self.u_max = np.array([p.u_max for p in true])
        self.travel = _travel(self.stage)
        self.twin = TwinInterface(self.stage, fs=self.fs, substeps=substeps, axis=TWIN_AXES, seed=self.seed)
        self.lock = threading.RLock()
        self.changed = threading.Condition(self.lock)
        self.log: deque[tuple[int, str]] = deque(maxlen=100_000)  # (servo cycle, command) of the last commands
        self.failures = 0                              # twin failures so far (each one: error 555)
        self.last_failure = ""
        self._t0_wall = None
        self._clock = None
        self._stop_clock = threading.Event()
        self.lag = 0.0                                 # real time: how far the clock fell behind [s]
        self.cycle_by_cycle = False                    # True: never the block call (the two paths agree)
        self._lag_warned = False
        self._restart()
        for c in self.servos:   # load the servo's kernel now, not in the first closed-loop cycle
            c.step(0.0, 0.0)
            c.reset()

    # -- set-up ---------------------------------------------------------------------------------
    def reboot(self) -> None:
        """RBT: back to the state at power-on (plant at rest, clock at 0, noise stream restarted)"""
        with self.lock:
            self._restart()
            self.log.clear()
            for c in self.servos:
                c.reset()
            if self._t0_wall is not None:
                self._t0_wall = time.perf_counter()

    def _restart(self) -> None:
        """everything at power-on: plant at rest, servos off, generators and recorder idle"""
        self.k = 0
        self._k_twin = 0                   # servo cycle at which the twin was (re)started
        self.twin.open()
        self.servo = np.zeros(3, dtype=bool)
        self.target = np.zeros(3)          # MOV target [um]
        self.openloop = self.u_min.copy()  # SVA value [V]
        self._y = self.twin.read() * 1e6   # reading at the current cycle [um]
        self._off_target = np.zeros(3, dtype=np.int64)  # last cycle with |r - y| beyond the tolerance
        self.tables = [np.zeros(0) for _ in range(N_WAVE_TABLES)]
        self.generators = [_Generator() for _ in range(N_GENERATORS)]
        self.recorder = _Recorder(data=np.zeros((N_RECORD_TABLES, self.record_points)))

    @property
    def t(self) -> float:
        """controller time [s] (servo cycles done / fs)"""
        return self.k * self.dt

    # -- clock ----------------------------------------------------------------------------------
    def start_clock(self, tick: float = 0.002) -> None:
        """real time: start the thread that keeps the controller at the wall-clock time"""
        if self.lockstep or self._clock is not None:
            return
        self._t0_wall = time.perf_counter() - self.t
        self._stop_clock.clear()
        self._clock = threading.Thread(target=self._run_clock, args=(tick,), name="gcs-clock", daemon=True)
        self._clock.start()

    def stop_clock(self) -> None:
        if self._clock is not None:
            self._stop_clock.set()
            self._clock.join()
            self._clock = None

    def _run_clock(self, tick):
        while not self._stop_clock.wait(tick):
            with self.changed:
                self.sync()
                self.changed.notify_all()

    def sync(self) -> None:
        """real time: advance to the wall-clock time (no-op in lockstep)"""
        if self.lockstep or self._t0_wall is None:
            return
        k_wall = int((time.perf_counter() - self._t0_wall) * self.fs)
        behind = k_wall - self.k
        if behind > 0:
            budget = max(1, int(0.05 * self.fs))  # at most 50 ms of cycles per call, so commands are not starved
            self.advance(min(behind, budget))
            self.lag = max(0.0, (k_wall - self.k) * self.dt)
            if self.lag > 0.1 and not self._lag_warned:
                self._lag_warned = True
                log.warning("the virtual controller runs slower than real time (%.0f ms behind the wall clock "
                            "at t = %.3f s); time stays consistent, it only passes more slowly", 1e3 * self.lag, self.t)

    # -- time advance ---------------------------------------------------------------------------
    def advance(self, n: int) -> None:
        """advance ``n`` servo cycles"""
        while n > 0:
            m = min(n, _CHUNK)
            self._advance(m)
            n -= m

    def _inputs(self, n: int) -> np.ndarray:
        """per cycle and axis over the next n cycles: the target [um] (servo on) or voltage [V]"""
        v = np.empty((n, 3))
        k = self.k + np.arange(n)
        for i, g in enumerate(self.generators):
            if g.running:
                j = k - g.k_start
                length = g.n_points * g.rate
                if g.cycles > 0:
                    j = np.minimum(j, g.cycles * length - 1)  # after the last cycle: hold the last point
                v[:, i] = g.values[(j % length) // g.rate]
            else:
                v[:, i] = self.target[i] if self.servo[i] else self.openloop[i]
        return v

    def _advance(self, n: int) -> None:
        v = self._inputs(n)
        try:
            if self.cycle_by_cycle:
                blk = self._advance_mixed(v)
            elif not self.servo.any():
                blk = self.twin.run(v)
            elif self.servo.all() and _builtin(self.servos):
                blk = self.twin.run(v * 1e-6, controllers=self.servos, derivatives=self._derivatives(n))
            else:
                blk = self._advance_mixed(v)
        except SimulationError as exc:
            self._twin_failed(exc)
            return
        y = blk.y * 1e6
        tgt = np.where(self.servo, v, self.target)
        self._track_target(tgt, y)
        self._record(tgt, y, blk.u)
        self.k += n
        self._y = self.twin.read() * 1e6
        self._end_generators()

    def _derivatives(self, n: int) -> np.ndarray:
        """(n, 3, 2) target derivatives for the servos: 0 for an axis holding a commanded target (a MOV is
        a step: the kernels' estimate of its derivatives would be a spike), NaN (derived by the kernel)
        for an axis following its wave generator"""
        d = np.zeros((n, 3, 2))
        for i, g in enumerate(self.generators):
            if g.running:
                d[:, i, :] = np.nan
        return d

    def _advance_mixed(self, v):
        """cycle by cycle: servo axes through their controllers, the others open loop"""
        from ..twin import TwinBlock

        n = v.shape[0]
        ys, us, xs = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        u = np.empty(3)
        tw = self.twin
        for k in range(n):
            y = tw.read()
            xs[k] = tw.x
            for i in range(3):
                if not self.servo[i]:
                    u[i] = v[k, i]
                elif self.generators[i].running:
                    u[i] = self.servos[i].step(y[i], v[k, i] * 1e-6)
                else:  # a commanded target: a step, its derivatives are 0
                    u[i] = self.servos[i].step(y[i], v[k, i] * 1e-6, 0.0, 0.0)
            tw.write(u)
            ys[k] = y
            us[k] = tw.u_applied
        return TwinBlock(ys, us, xs)

    def _twin_failed(self, exc) -> None:
        """the twin diverged (e.g. an unstable servo): servos off, generators stopped, plant restarted at
        rest; every connection's next command reports GCS error 555 (see ``failures``)"""
        self.failures += 1
        self.last_failure = f"t = {self.t:.6g} s: {exc}; servos switched off, plant restarted at rest"
        self.twin.open()
        self._k_twin = self.k
        self.servo[:] = False
        self.openloop = self.u_min.copy()
        for g in self.generators:
            g.running = False
        self.recorder.active = False
        self._y = self.twin.read() * 1e6

    def _track_target(self, tgt, y):
        off = np.abs(tgt - y) > self.on_target_tolerance
        for i in range(3):
            if self.servo[i] and off[:, i].any():
                self._off_target[i] = self.k + int(np.flatnonzero(off[:, i])[-1])

    def _record(self, tgt, y, u):
        rec = self.recorder
        if not rec.active:
            return
        n = tgt.shape[0]
        first = rec.k_start + rec.n * rec.rate            # cycle of the next point
        if first >= self.k + n:
            return
        room = self.record_points - rec.n
        idx = np.arange(first - self.k, n, rec.rate)[:room]
        m = idx.size
        src = {1: tgt, 2: y, 3: tgt - y, 7: u}
        for t, (source, option) in enumerate(rec.config):
            if option == 0:
                rec.data[t, rec.n:rec.n + m] = 0.0
            else:
                rec.data[t, rec.n:rec.n + m] = src[option][idx, AXES.index(source)]
        rec.n += m
        if rec.n >= self.record_points:
            rec.active = False

    def _end_generators(self):
        for i, g in enumerate(self.generators):
            if g.running and g.cycles > 0 and self.k - g.k_start >= g.cycles * g.n_points * g.rate:
                self._stop_generator(i)

    def _stop_generator(self, i):
        """stop generator i; its axis holds the output of the last cycle"""
        g = self.generators[i]
        if not g.running:
            return
        j = max(0, self.k - 1 - g.k_start)
        length = g.n_points * g.rate
        if g.cycles > 0:
            j = min(j, g.cycles * length - 1)
        g.last = float(g.values[(j % length) // g.rate])
        g.running = False
        if self.servo[i]:
            self.target[i] = g.last
        else:
            self.openloop[i] = min(max(g.last, self.u_min[i]), self.u_max[i])

    # -- waiting (lockstep) ---------------------------------------------------------------------
    def wait_until(self, done, *, horizon: float = WAIT_HORIZON, step=None) -> bool:
        """lockstep: advance until ``done()`` (at most ``horizon`` s, ``step`` cycles at a time -- an
        int, or a function giving the next step -- releasing the lock between steps); real time:
        just ``done()``"""
        if not self.lockstep:
            return done()
        if step is None:
            step = max(1, int(round(0.002 * self.fs)))
        end = self.k + int(round(horizon * self.fs))
        while not done() and self.k < end:
            with self.lock:
                n = step() if callable(step) else step
                self.advance(max(1, min(n, end - self.k)))
        return done()

    def poll(self) -> None:
        """lockstep: let :data:`POLL_QUANTUM` s pass (a query whose state nothing is about to change)"""
        if self.lockstep:
            with self.lock:
                self.advance(max(1, int(round(POLL_QUANTUM * self.fs))))

    def generators_end(self) -> int | None:
        """servo cycle at which the last running finite generator ends (None: none will end)"""
        ends = [g.k_start + g.cycles * g.n_points * g.rate for g in self.generators if g.running and g.cycles > 0]
        if any(g.running and g.cycles == 0 for g in self.generators) or not ends:
            return None
        return max(ends)

    def wait_generators(self) -> None:
        """lockstep: run until every running generator has ended (a generator without end: one poll)"""
        end = self.generators_end()
        if end is None:
            if any(g.running for g in self.generators):
                self.poll()
            return
        self.wait_until(lambda: not any(g.running for g in self.generators),
                        step=lambda: min(_CHUNK, (self.generators_end() or self.k + 1) - self.k))

    # -- state queries --------------------------------------------------------------------------
    def position(self, i: int) -> float:
        """sensor reading of axis i now [um]"""
        return float(self._y[i])

    def voltage(self, i: int) -> float:
        """voltage held on the last cycle [V]"""
        return float(self.twin.u_applied[i]) if self.k > self._k_twin else float(self.openloop[i])

    def current_target(self, i: int) -> float:
        """the target the servo follows now [um] (wave output while a generator runs)"""
        g = self.generators[i]
        if g.running:
            return float(self._inputs(1)[0, i])
        return float(self.target[i])

    def on_target(self, i: int) -> bool:
        if not self.servo[i] or self.generators[i].running:
            return False
        if abs(self.current_target(i) - self._y[i]) > self.on_target_tolerance[i]:
            return False
        return self.k - self._off_target[i] >= int(round(self.settling_time[i] * self.fs))

    def moving(self, i: int) -> bool:
        return self.generators[i].running or (bool(self.servo[i]) and not self.on_target(i))

    # -- commands (semantics; syntax lives in commands.py) --------------------------------------
    def set_servo(self, i: int, on: bool) -> None:
        if self.generators[i].running:
            raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"axis {AXES[i]}: stop its wave generator before SVO")
        if on and not self.servo[i]:
            self.servos[i].reset()
            self.target[i] = self._y[i]          # bumpless: hold where the stage is
            self._off_target[i] = self.k
        elif not on and self.servo[i]:
            self.openloop[i] = self.voltage(i)   # bumpless: hold the last voltage
        self.servo[i] = on

    def check_move(self, i: int, target_um: float) -> None:
        """raise the GCS error a move of axis i to ``target_um`` would cause"""
        if not self.servo[i]:
            raise GCSFault("PI_CNTR_MOVE_WITHOUT_REF_OR_NO_SERVO", f"axis {AXES[i]}")
        if self.generators[i].running:
            raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"axis {AXES[i]}")
        lo, hi = self.travel
        if not lo <= target_um <= hi:
            raise GCSFault("PI_CNTR_POS_OUT_OF_LIMITS", f"axis {AXES[i]}: {target_um:g} um not in [{lo:g}, {hi:g}]")

    def move(self, i: int, target_um: float) -> None:
        self.check_move(i, target_um)
        self.target[i] = target_um

    def check_openloop(self, i: int, volts: float) -> None:
        """raise the GCS error setting axis i's open-loop value to ``volts`` would cause"""
        if self.servo[i]:
            raise GCSFault("PI_CNTR_OPENLOOP_VALUE_SET_WHEN_SERVO_ON", f"axis {AXES[i]}")
        if self.generators[i].running:
            raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"axis {AXES[i]}")
        if not self.u_min[i] <= volts <= self.u_max[i]:
            raise GCSFault("PI_CNTR_VOL_OUT_OF_LIMITS", f"axis {AXES[i]}: {volts:g} V not in "
                           f"[{self.u_min[i]:g}, {self.u_max[i]:g}]")

    def set_openloop(self, i: int, volts: float) -> None:
        self.check_openloop(i, volts)
        self.openloop[i] = volts

    def stop(self, axes=range(3)) -> None:
        """STP / HLT / #24: generators stopped, servo axes hold their current reading"""
        for i in axes:
            self._stop_generator(i)
            if self.servo[i]:
                self.target[i] = self._y[i]

    def write_wave(self, table: int, mode: str, first: int, points: np.ndarray) -> None:
        """points into wave table ``table`` (1-based): ``X`` new table of ``points`` starting at
        point ``first`` = 1; ``&`` append at ``first`` = length + 1; ``+`` add to the existing points
        ``first`` .. ``first + len - 1``"""
        self._check_table_free(table)
        cur = self.tables[table - 1]
        if mode == "X":
            if first != 1:
                raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", "a new wave table (X) starts at point 1")
            new = points.copy()
        elif mode == "&":
            if first != cur.size + 1:
                raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"append (&) continues at point {cur.size + 1}, got {first}")
            new = np.concatenate([cur, points])
        else:  # "+"
            if first < 1 or first - 1 + points.size > cur.size:
                raise GCSFault("PI_CNTR_PARAM_OUT_OF_RANGE", f"add (+) needs existing points {first} .. "
                               f"{first + points.size - 1}; the table has {cur.size}")
            new = cur.copy()
            new[first - 1:first - 1 + points.size] += points
        if new.size > self.wave_points:
            raise GCSFault("PI_CNTR_WAVE_TOO_LARGE", f"{new.size} points, the table holds {self.wave_points}")
        self.tables[table - 1] = new

    def clear_wave(self, table: int) -> None:
        self._check_table_free(table)
        self.tables[table - 1] = np.zeros(0)

    def _check_table_free(self, table):
        for g in self.generators:
            if g.running and g.table == table:
                raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"wave table {table} is being played")

    def select_table(self, i: int, table: int) -> None:
        g = self.generators[i]
        if g.running:
            raise GCSFault("PI_CNTR_WAVE_GENERATOR_ACTIVE", f"wave generator {i + 1}")
        g.table = table

    def start_generator(self, i: int) -> None:
        g = self.generators[i]
        if g.running:
            return
        if g.table == 0 or self.tables[g.table - 1].size == 0:
            raise GCSFault("PI_CNTR_NO_WAVE_SELECTED", f"wave generator {i + 1}")
        g.values = self.tables[g.table - 1].copy()
        g.n_points = g.values.size
        g.k_start = self.k
        g.running = True

    def finished_cycles(self, i: int) -> int:
        g = self.generators[i]
        if g.n_points == 0:
            return 0
        done = (self.k - g.k_start) // (g.n_points * g.rate)
        return int(min(done, g.cycles) if g.cycles > 0 else done)

    # -- data recorder --------------------------------------------------------------------------
    def configure_recorder(self, table=None, source=None, option=None, trigger=None, rate=None) -> None:
        """DRC / DRT / RTR: change the configuration; the recording is cleared and re-armed"""
        rec = self.recorder
        if table is not None:
            rec.config[table - 1] = (source, option)
        if trigger is not None:
            rec.trigger = trigger
        if rate is not None:
            rec.rate = rate
        rec.active = False
        rec.n = 0
        rec.generation += 1
        if rec.trigger == 4:
            self.trigger_recorder()

    def trigger_recorder(self) -> None:
        rec = self.recorder
        rec.active = True
        rec.k_start = self.k
        rec.n = 0
        rec.generation += 1

    def command_event(self, kind: str) -> None:
        """a command was executed: ``"wave"`` (a generator started), ``"position"`` (a target or
        open-loop value changed) or ``"other"``; starts the recording when the trigger says so"""
        trig = self.recorder.trigger
        if (trig == 0 and kind == "wave") or (trig == 1 and kind in ("wave", "position")) or trig == 2:
            self.trigger_recorder()
            if trig == 2:
                self.recorder.trigger = 0

    def record_rows(self, tables, first: int, count: int) -> np.ndarray:
        """rows ``first`` .. ``first + count - 1`` (1-based) of the record ``tables`` -> (count, n_tables)"""
        return self.recorder.data[np.asarray(tables) - 1, first - 1:first - 1 + count].T.copy()

    # -- inspection -----------------------------------------------------------------------------
    def describe(self) -> str:
        return (f"virtual GCS controller: axes 1, 2, 3 = {self.stage.name} x, y, z; servo {self.servo_name} at "
                f"{self.fs:g} Hz; {'lockstep' if self.lockstep else 'real-time'} clock; travel "
                f"{self.travel[0]:g} to {self.travel[1]:g} um; voltage {self.u_min[0]:g} to {self.u_max[0]:g} V")


def _builtin(ctrls) -> bool:
    from ...controllers.registry import builtin_kind

    return builtin_kind(ctrls[0].kernel.step) >= 0 and len({c.kernel.step for c in ctrls}) == 1


SERVO_FAMILIES = ("pid",)
"""the servo families the virtual controller designs for its twin itself (``servo="pid"``)"""


def _servos(servo, stage, fs):
    """three controllers (one per axis) and a name for the servo choice"""
    from pathlib import Path

    from ...controllers.baselines import design_pid
    from ...controllers.serialization import controller_from_gains, load_gains

    if isinstance(servo, str) and servo in SERVO_FAMILIES:
        f = 20e3 if fs is None else real("fs", fs, low=1e3, high=1e5)
        designs = {}  # one design per distinct nominal axis (the twin's three are alike)
        for a in TWIN_AXES:
            key = stage.nominal_params(a)
            if key not in designs:
                # a controller's servo as shipped: PID + feedforward, no notch set up yet (METHOD's B1)
                designs[key] = design_pid(stage, fs=f, axis=a, kd=0.0, notch=False)
        ctrls = [controller_from_gains(designs[stage.nominal_params(a)]) for a in TWIN_AXES]
        return ctrls, "PID + feedforward"
    if isinstance(servo, (str, Path)):
        gains = load_gains(Path(servo))
        name = f"{Path(servo).name}"
    else:
        gains = servo
        name = type(gains).__name__
    if fs is not None and abs(real("fs", fs, positive=True) - gains.fs) > 1e-9 * gains.fs:
        raise ParameterError(f"the servo runs at its design rate {gains.fs:g} Hz; fs={fs:g} disagrees (leave fs unset)")
    ctrls = [controller_from_gains(gains) for _ in TWIN_AXES]
    return ctrls, f"{ctrls[0].kind} ({name})"


def _travel(stage) -> tuple[float, float]:
    """closed-loop travel [um]: 0 to the top of the quasi-static band of the nominal x axis (u_max on
    the ascending branch), rounded down to 0.1 um"""
    from ...models.statics import reachable_band

    hi = reachable_band(stage.nominal_params("x"))[1] * 1e6
    return 0.0, math.floor(hi * 10.0) / 10.0
