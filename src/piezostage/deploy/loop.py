"""The real-time loop: read -> controller.step -> write, paced against ``time.perf_counter``.

Period k is due at t0 + k T_s. :meth:`RealTimeLoop.run` sleeps until shortly before the deadline
(``time.sleep`` overshoots by ~50-100 us on Linux), busy-waits the rest, then reads y_k, computes
u_k and writes it within the period (METHOD §4: u_k acts from the next period on). It records per
period the reference, measurement, output, the computation time (read start -> write end) and the
lateness (start - deadline); a period whose write ends after the next deadline is an *overrun*. A
late period is not skipped: the controller's dt is fixed, so the loop runs it at once and the
lateness shows how far behind it is (``SafetyLimits.max_lateness`` stops a run that falls behind).

What pure Python can pace (``benchmarks/bench_deploy.py``, a shared 2-CPU Linux machine): one period
against the twin costs ~5-15 us (``controller.step()`` ~0.45 us of it), and the busy-wait puts the
median period start within ~0.1 us of its deadline at 1-10 kHz; the tail is set by the operating
system, not by the loop: preemptions of 0.1-8 ms make 0.05-1 % of the periods overrun. That is
usable for lab work at 1-5 kHz with the lateness recorded, not for hard real time; for 10-20 kHz on
hardware, export the controller with :func:`~piezostage.deploy.c_export.export_c` and run it on the
target. ``realtime=False`` runs the
periods back to back in lockstep with the interface (no pacing): against
:class:`~piezostage.deploy.twin.TwinInterface` this reproduces :func:`~piezostage.simulate` exactly.

Recording (``recording=path``, a ``.npz`` file written atomically): at the end of the run, also
after a safety stop or an interruption. For long runs a complete segment file of the samples since
the last checkpoint is written every ``checkpoint_every`` seconds by a background thread
(``<stem>.part-NNNNNN.npz`` beside the recording; the periodic cost is proportional to the new
samples only; while it runs, the GIL switch interval is lowered to 50 us so that the writer takes
the interpreter in short slices). The final recording replaces the segments; after a hard kill,
:func:`load_recording` joins the segments that were written.
"""

from __future__ import annotations

import gc
import json
import math
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validation import integer, real
from ..errors import DataError, ParameterError
from .base import DeployError, SafetyLimits, SafetyStopError

__all__ = ["RealTimeLoop", "LoopResult", "load_recording", "pacing_stats"]

RECORDING_FORMAT = "piezostage-loop-recording"
#: default busy-wait before each deadline [s]: time.sleep overshoots by ~50-100 us under the default
#: scheduler; under SCHED_FIFO it wakes within ~10 us, and the loop must leave the CPU part of every
#: period (Linux throttles real-time threads to sched_rt_runtime_us = 95 % of each second: a thread
#: that never sleeps is stopped for 50 ms every second)
_SPIN = 2e-4
_SPIN_FIFO = 5e-5
#: GIL switch interval while a checkpoint thread exists [s] (Python's default 5 ms would let a
#: checkpoint write hold the loop for several periods)
_SWITCH = 5e-5
_ARRAYS = ("t", "r", "y", "u", "compute", "lateness")


@dataclass(frozen=True)
class LoopResult:
    """One run of :class:`RealTimeLoop`; arrays have time first, then axis (never squeezed).

    * ``t`` (n,): scheduled instants k T_s [s]
    * ``r``, ``y``, ``u`` (n, n_axes): reference [m], measurement [m], voltage written [V]
    * ``compute`` (n,): read start -> write end [s]
    * ``lateness`` (n,): period start - deadline [s] (NaN in lockstep runs: there are no deadlines)

    ``fs`` [Hz]; ``realtime``: paced by the wall clock (False: as fast as possible); ``meta``: what the loop ran.
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    compute: np.ndarray
    lateness: np.ndarray
    fs: float
    realtime: bool
    overruns: int
    """periods whose write ended after the next deadline"""
    stop_reason: str = ""
    """"" for a complete run, else the SafetyStopError reason or "interrupted" / "error" """
    meta: dict = field(default_factory=dict)
    trip_time: np.ndarray | None = None
    """(n_axes,) time of each controller's supervisor trip [s] (NaN: not tripped, or no supervisor);
    after a trip the controller wrote its safe action (``controllers.supervisor``), the run went on"""

    def __post_init__(self):
        n_ax = self.u.shape[1] if self.u.ndim == 2 else 1
        tt = np.full(n_ax, np.nan) if self.trip_time is None else np.asarray(self.trip_time, dtype=float).reshape(n_ax)
        object.__setattr__(self, "trip_time", tt)

    @property
    def tripped(self) -> np.ndarray:
        """(n_axes,) bool: that axis's controller supervisor tripped during the run"""
        return np.isfinite(self.trip_time)

    @property
    def n_steps(self) -> int:
        return int(self.t.shape[0])

    @property
    def complete(self) -> bool:
        return self.stop_reason == ""

    def pacing(self) -> dict:
        """timing statistics, see :func:`pacing_stats`"""
        return pacing_stats(self)


def pacing_stats(result: LoopResult) -> dict:
    """lateness and computation-time percentiles [us], overruns and their fraction, achieved rate [Hz]

    ``result``: a :class:`LoopResult`.
    """
    out = {"fs": result.fs, "n_steps": result.n_steps, "overruns": result.overruns,
           "overrun_fraction": result.overruns / max(1, result.n_steps)}
    for name, arr in (("lateness", result.lateness), ("compute", result.compute)):
        a = arr[np.isfinite(arr)] * 1e6
        for q in (50, 90, 99, 99.9):
            out[f"{name}_p{q:g}_us"] = float(np.percentile(a, q)) if a.size else math.nan
        out[f"{name}_max_us"] = float(a.max()) if a.size else math.nan
    return out


class _Trip(Exception):
    def __init__(self, reason, detail):
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


class _Checkpointer:
    """background writer of complete segment files [lo, hi) of the preallocated recording arrays"""

    def __init__(self, path: Path, arrays: dict, meta: dict):
        from ..io import write_npz

        self.path, self.arrays, self.meta = path, arrays, meta
        # warm the writer path here (imports of zipfile & co. in the thread would hold the GIL for ms)
        write_npz(segment_path(path, 0), {"warm": np.zeros(1)})
        segment_path(path, 0).unlink()
        self.q: queue.Queue = queue.Queue()
        self.error: BaseException | None = None
        self.parts: list[Path] = []
        self.thread = threading.Thread(target=self._work, name="piezostage-checkpoint", daemon=True)
        self.thread.start()

    def _work(self):
        from ..io import write_npz

        while True:
            item = self.q.get()
            if item is None:
                return
            lo, hi = item
            try:
                part = segment_path(self.path, len(self.parts))
                data = {n: a[lo:hi] for n, a in self.arrays.items()}
                data["meta"] = np.array(json.dumps({**self.meta, "segment": [lo, hi]}))
                write_npz(part, data)
                self.parts.append(part)
            except BaseException as exc:  # reported by finish()
                self.error = exc

    def finish(self):
        self.q.put(None)
        self.thread.join()


def segment_path(path: Path, i: int) -> Path:
    return path.with_name(f"{path.stem}.part-{i:06d}.npz")


def _sample_reference(ref, n_steps, dt):
    from ..simulation.engine import _sample

    return _sample("reference", ref, n_steps, dt)


class RealTimeLoop:
    """Run ``controller`` against ``interface`` at ``fs`` [Hz] for ``duration`` [s].

    ``controller``: any :class:`~piezostage.controllers.base.Controller` (``dt`` must be 1/fs), or a
    sequence of one per axis. ``reference``: a :class:`~piezostage.signals.base.Signal` [m], a number,
    an (n,) array of samples or an (n, 3) array with derivatives (NaN = not given), or a sequence of
    those per axis; it is sampled at t_k = k T_s before the run, exactly as in ``simulate``.
    ``limits``: :class:`SafetyLimits`. ``realtime=False``: lockstep, no pacing. ``spin`` [s]: the
    busy-wait before each deadline, sleep before it (None: 200 us, or 50 us with ``priority``).
    ``lead`` [s]: time from start to the first deadline.
    ``recording``: ``.npz`` path (None = keep in memory only); ``checkpoint_every`` [s] of run time
    between segment files (None = no checkpoints). ``end_voltage``: "safe" writes ``limits.u_safe``
    after the last period, "hold" leaves the last output on the DAC. ``priority`` (Linux): run the
    loop thread under SCHED_FIFO at this priority (1-99; needs CAP_SYS_NICE or root), which removes
    most of the millisecond preemptions of a loaded machine; None leaves the scheduler alone.
    """

    def __init__(self, controller, interface, reference, fs: float, duration: float, *,
                 limits: SafetyLimits | None = None, realtime: bool = True, spin: float | None = None,
                 lead: float = 2e-3, recording=None, checkpoint_every: float | None = 10.0,
                 end_voltage: str = "safe", priority: int | None = None):
        self.fs = real("fs", fs, low=1.0, high=1e6)
        self.dt = 1.0 / self.fs
        self.duration = real("duration", duration, positive=True)
        self.n_steps = int(round(self.duration * self.fs))
        if self.n_steps < 1:
            raise ParameterError(f"duration={duration!r} s is shorter than one period at fs={self.fs:g} Hz")
        ctrls = list(controller) if isinstance(controller, (list, tuple)) else [controller]
        for c in ctrls:
            if not (hasattr(c, "step") and hasattr(c, "reset") and hasattr(c, "dt")):
                raise ParameterError(f"controller must have dt, reset() and step(y, r, r_dot, r_ddot), got "
                                     f"{type(c).__name__}")
            if abs(c.dt - self.dt) > 1e-9 * self.dt:
                raise ParameterError(f"controller runs at {1 / c.dt:g} Hz but the loop at fs={self.fs:g} Hz; design it "
                                     "for that rate")
        self.controllers = ctrls
        self.n_axes = len(ctrls)
        for name in ("open", "read", "write", "close"):
            if not callable(getattr(interface, name, None)):
                raise ParameterError(f"interface must implement the StageInterface protocol (open, read, write, close); "
                                     f"{type(interface).__name__} has no {name}()")
        self.interface = interface
        refs = list(reference) if isinstance(reference, (list, tuple)) else [reference] * self.n_axes
        if len(refs) != self.n_axes:
            raise ParameterError(f"reference: got {len(refs)} references for {self.n_axes} controllers (axes)")
        self._R = np.stack([_sample_reference(r, self.n_steps, self.dt) for r in refs], axis=1)  # (n, n_ax, 3)
        self.limits = SafetyLimits() if limits is None else limits
        if not isinstance(self.limits, SafetyLimits):
            raise ParameterError(f"limits must be a SafetyLimits, got {type(self.limits).__name__}")
        if not isinstance(realtime, bool):
            raise ParameterError(f"realtime must be True or False, got {realtime!r}")
        self.realtime = realtime
        if spin is None:  # under SCHED_FIFO the loop must sleep part of every period (RT throttling)
            spin = _SPIN if priority is None else _SPIN_FIFO
        self.spin = real("spin", spin, nonnegative=True)
        self.lead = real("lead", lead, nonnegative=True)
        self.recording = None if recording is None else Path(recording)
        if self.recording is not None and self.recording.suffix != ".npz":
            raise ParameterError(f"recording must be a .npz path, got {str(self.recording)!r}")
        self.checkpoint_every = None if checkpoint_every is None else real("checkpoint_every", checkpoint_every,
                                                                             positive=True)
        if end_voltage not in ("safe", "hold"):
            raise ParameterError(f"end_voltage must be 'safe' or 'hold', got {end_voltage!r}")
        self.end_voltage = end_voltage
        self.priority = None if priority is None else integer("priority", priority, low=1, high=99)
        if self.priority is not None and not hasattr(os, "sched_setscheduler"):
            raise ParameterError("priority= needs a POSIX real-time scheduler (Linux); use priority=None here")

    # ---------------------------------------------------------------------------------------------
    def run(self) -> LoopResult:
        """open the interface, run the periods, close it; returns the :class:`LoopResult`.

        Raises :class:`SafetyStopError` (with ``.result``) when a limit trips; re-raises interface
        errors and KeyboardInterrupt after writing the safe voltage and the recording.
        """
        n, n_ax, T = self.n_steps, self.n_axes, self.dt
        lim = self.limits
        y_lo, y_hi, u_lo, u_hi = lim.bounds()
        max_nf = lim.max_nonfinite
        max_late = math.inf if (lim.max_lateness is None or not self.realtime) else lim.max_lateness
        rec = {"t": np.arange(n) * T, "r": self._R[:, :, 0].copy(), "y": np.full((n, n_ax), np.nan),
               "u": np.full((n, n_ax), np.nan), "compute": np.full(n, np.nan), "lateness": np.full(n, np.nan)}
        Y, U, COMP, LATE = rec["y"], rec["u"], rec["compute"], rec["lateness"]
        refs = [(self._R[:, i, 0].tolist(), self._R[:, i, 1].tolist(), self._R[:, i, 2].tolist()) for i in range(n_ax)]
        steps = [c.step for c in self.controllers]
        single = n_ax == 1
        r0, rd0, rdd0 = refs[0]
        step0 = steps[0]
        iface = self.interface
        read, write = iface.read, iface.write
        u_safe = lim.u_safe if single else [lim.u_safe] * n_ax
        meta = self._meta()
        ck_every = (0 if self.checkpoint_every is None or self.recording is None
                    else max(1, int(round(self.checkpoint_every * self.fs))))
        ckpt = _Checkpointer(self.recording, rec, meta) if ck_every else None
        perf, sleep, spin, realtime = time.perf_counter, time.sleep, self.spin, self.realtime
        overruns = 0
        nonfinite = 0
        k = 0
        stop = ""
        trip = None
        for c in self.controllers:
            try:  # load the compiled kernel now, not in the first period (a non-finite y leaves the state alone)
                c.step(math.nan, 0.0, math.nan, math.nan)
            except Exception:  # noqa: BLE001 - a controller without that contract: reset() below anyway
                pass
            c.reset()
        gc_was = gc.isenabled()
        switch = sys.getswitchinterval()
        if ckpt is not None:  # the writer thread gets and gives back the GIL in short slices, not 5 ms ones
            sys.setswitchinterval(_SWITCH)
        sched = self._raise_priority()
        try:
            iface.open()
        except BaseException:
            if sched is not None:
                os.sched_setscheduler(0, *sched)
            sys.setswitchinterval(switch)
            raise
        try:
            gc.disable()  # a collection pause is a missed period; the loop allocates little
            t0 = perf() + self.lead
            last_ck = 0
            for k in range(n):
                deadline = t0 + k * T
                if realtime:
                    rem = deadline - perf()
                    if rem > spin:
                        sleep(rem - spin)
                    while perf() < deadline:
                        pass
                ts = perf()
                try:
                    yv = read()
                except Exception as exc:
                    raise _Trip("interface", f"interface read() failed: {exc!r}") from exc
                if single:
                    y = float(yv)
                    Y[k, 0] = y
                    if not math.isfinite(y):
                        nonfinite += 1
                        if nonfinite > max_nf:
                            raise _Trip("nonfinite_y", f"{nonfinite} consecutive non-finite measurements "
                                                       f"(limit max_nonfinite={max_nf})")
                    else:
                        nonfinite = 0
                        if not y_lo <= y <= y_hi:
                            raise _Trip("y_range", f"y = {y!r} m outside [y_min, y_max] = [{y_lo}, {y_hi}] m")
                    u = step0(y, r0[k], rd0[k], rdd0[k])
                    if not u_lo <= u <= u_hi:
                        raise _Trip("u_range", f"controller output u = {u!r} V outside [u_min, u_max] = [{u_lo}, {u_hi}] V")
                else:
                    u = self._multi(k, yv, Y, refs, steps, y_lo, y_hi, u_lo, u_hi)
                    bad = ~np.isfinite(Y[k])
                    nonfinite = nonfinite + 1 if bad.any() else 0
                    if nonfinite > max_nf:
                        raise _Trip("nonfinite_y", f"{nonfinite} consecutive periods with a non-finite measurement "
                                                   f"(limit max_nonfinite={max_nf})")
                try:
                    write(u)
                except Exception as exc:
                    raise _Trip("interface", f"interface write() failed: {exc!r}") from exc
                te = perf()
                U[k] = u
                COMP[k] = te - ts
                if realtime:
                    late = ts - deadline
                    LATE[k] = late
                    if te > deadline + T:
                        overruns += 1
                    if late > max_late:
                        raise _Trip("lateness", f"period started {late * 1e3:.3g} ms after its deadline "
                                                f"(limit max_lateness={max_late * 1e3:.3g} ms)")
                if ckpt is not None and k + 1 - last_ck >= ck_every:
                    ckpt.q.put((last_ck, k + 1))
                    last_ck = k + 1
            k = n
        except _Trip as t:
            trip = t
            stop = t.reason
        except KeyboardInterrupt:
            stop = "interrupted"
            raise
        except BaseException:
            stop = "error"
            raise
        finally:
            if gc_was:
                gc.enable()
            sys.setswitchinterval(switch)
            if sched is not None:
                os.sched_setscheduler(0, *sched)
            n_done = n if not stop else min(n, k + 1)
            if stop and k < n and np.isnan(U[k]).any():
                U[k] = lim.u_safe  # what the stage got in the period that stopped the run
            safe_error = None
            try:
                if stop or self.end_voltage == "safe":
                    write(u_safe)
            except Exception as exc:  # noqa: BLE001 - reported below, after the recording is saved
                safe_error = exc
            finally:
                try:
                    iface.close()
                finally:
                    result = self._finish(rec, n_done, overruns, stop, meta, ckpt)
        if trip is not None:
            where = f"; recording in {str(self.recording)!r}" if self.recording is not None else ""
            wrote = ("wrote the safe voltage" if safe_error is None
                     else f"writing the safe voltage FAILED ({safe_error!r}) for")
            raise SafetyStopError(f"safety stop at sample {k} (t = {k * T:.6g} s): {trip.detail}; {wrote} "
                                  f"u_safe = {lim.u_safe:g} V{where}", reason=trip.reason, sample=k,
                                  result=result) from trip.__cause__
        if safe_error is not None:
            raise DeployError(f"the run completed but writing the safe voltage u_safe = {lim.u_safe:g} V at the end "
                              f"failed: {safe_error!r}") from safe_error
        return result

    def _raise_priority(self):
        """switch the calling thread to SCHED_FIFO; returns the (policy, param) to restore, or None"""
        if self.priority is None:
            return None
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except OSError as exc:
            raise DeployError(f"priority={self.priority}: cannot switch to SCHED_FIFO ({exc.strerror}); run with "
                              "CAP_SYS_NICE (or as root), or pass priority=None") from exc
        return old

    def _multi(self, k, yv, Y, refs, steps, y_lo, y_hi, u_lo, u_hi):
        ys = np.asarray(yv, dtype=float).reshape(-1)
        if ys.shape[0] != self.n_axes:
            raise _Trip("interface", f"interface read() returned {ys.shape[0]} values for {self.n_axes} axes")
        Y[k] = ys
        out = []
        for i in range(self.n_axes):
            y = ys[i]
            if math.isfinite(y) and not y_lo <= y <= y_hi:
                raise _Trip("y_range", f"y[{i}] = {y!r} m outside [y_min, y_max] = [{y_lo}, {y_hi}] m")
            r, rd, rdd = refs[i]
            u = steps[i](y, r[k], rd[k], rdd[k])
            if not u_lo <= u <= u_hi:
                raise _Trip("u_range", f"controller {i} output u = {u!r} V outside [u_min, u_max] = [{u_lo}, {u_hi}] V")
            out.append(u)
        return out

    def _meta(self) -> dict:
        from .. import __version__

        return {"format": RECORDING_FORMAT, "piezostage_version": __version__, "fs": self.fs,
                "n_steps_planned": self.n_steps, "n_axes": self.n_axes, "realtime": self.realtime,
                "controllers": [getattr(c, "kind", type(c).__name__) for c in self.controllers],
                "interface": type(self.interface).__name__, "limits": {
                    k: getattr(self.limits, k) for k in ("y_min", "y_max", "u_min", "u_max", "max_nonfinite",
                                                         "max_lateness", "u_safe")},
                "units": {"t": "s", "r": "m", "y": "m", "u": "V", "compute": "s", "lateness": "s"}}

    def _finish(self, rec, n_done, overruns, stop, meta, ckpt) -> LoopResult:
        trips = [float(getattr(c, "trip_time", math.nan)) for c in self.controllers]
        meta = {**meta, "n_steps": n_done, "overruns": overruns, "stop_reason": stop,
                "trip_time_s": [t if math.isfinite(t) else None for t in trips]}
        arrays = {name: rec[name][:n_done].copy() for name in _ARRAYS}
        if ckpt is not None:
            ckpt.finish()
        if self.recording is not None:
            from ..io import write_npz

            write_npz(self.recording, {**arrays, "meta": np.array(json.dumps(meta))})
            for part in (ckpt.parts if ckpt is not None else ()):
                part.unlink(missing_ok=True)
        if ckpt is not None and ckpt.error is not None and not stop:
            raise DataError(f"writing a checkpoint of {str(self.recording)!r} failed: {ckpt.error}") from ckpt.error
        return LoopResult(**arrays, fs=self.fs, realtime=self.realtime, overruns=overruns, stop_reason=stop, meta=meta,
                          trip_time=np.array(trips))


def _result_from(arrays: dict, meta: dict) -> LoopResult:
    trips = meta.get("trip_time_s")
    trip_time = None if trips is None else np.array([math.nan if t is None else float(t) for t in trips])
    return LoopResult(**{n: arrays[n] for n in _ARRAYS}, fs=float(meta["fs"]), realtime=bool(meta["realtime"]),
                      overruns=int(meta.get("overruns", 0)), stop_reason=str(meta.get("stop_reason", "")), meta=meta,
                      trip_time=trip_time)


def _read_npz(path: Path) -> tuple[dict, dict]:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {n: z[n] for n in _ARRAYS}
            meta = json.loads(str(z["meta"]))
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"{str(path)!r} is not a readable loop recording: {exc}") from exc
    if meta.get("format") != RECORDING_FORMAT:
        raise DataError(f"{str(path)!r} is not a loop recording (format={meta.get('format')!r})")
    return arrays, meta


def load_recording(path) -> LoopResult:
    """Read a recording written by :class:`RealTimeLoop`; when only checkpoint segments exist (the
    process was killed), join them (``stop_reason`` "killed", samples up to the last checkpoint).

    ``path``: the recording's folder or file.
    """
    path = Path(path)
    if path.exists():
        arrays, meta = _read_npz(path)
        return _result_from(arrays, meta)
    parts = []
    while segment_path(path, len(parts)).exists():
        parts.append(_read_npz(segment_path(path, len(parts))))
    if not parts:
        raise DataError(f"no recording {str(path)!r} and no checkpoint segments beside it")
    arrays = {n: np.concatenate([p[0][n] for p in parts]) for n in _ARRAYS}
    meta = {**parts[-1][1], "n_steps": int(arrays["t"].shape[0]), "stop_reason": "killed"}
    meta.pop("segment", None)
    with np.errstate(invalid="ignore"):  # lateness is NaN in lockstep runs: no overruns there
        meta["overruns"] = int(np.sum(arrays["lateness"] + arrays["compute"] > 1.0 / float(meta["fs"])))
    return _result_from(arrays, meta)
