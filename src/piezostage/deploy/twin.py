"""The digital twin behind the :class:`~piezostage.deploy.base.StageInterface` protocol.

:class:`TwinInterface` steps the simulator's plant one control period per ``write``: ``read()``
samples the sensor (lag, noise, ADC) at t_k, ``write(u)`` passes u_k through the input chain
(saturation, DAC, delay, slew) and integrates the plant over [t_k, t_{k+1}) with RK4 substeps.
Both run the simulator's own compiled code (``models._kernels.sensor_out`` / ``quantize`` and one
period of ``simulation._kernels.closed_loop`` with the open-loop kernel fed the voltage), so a
lockstep :class:`~piezostage.deploy.loop.RealTimeLoop` reproduces :func:`~piezostage.simulate` of the
same controller, plant, seed and reference sample for sample, including the cross-coupling of
several axes. :meth:`TwinInterface.run` advances many periods in one call of the same compiled loop,
open loop (voltages) or closed loop under built-in controller kernels, with the same result as as many
``read()``/``write()`` periods (a virtual controller's servo, :mod:`piezostage.deploy.gcs`).
:meth:`TwinInterface.lockstep` runs the periods of a lockstep
:class:`~piezostage.deploy.loop.RealTimeLoop` of one built-in controller (plus an added voltage, the
injection of a loop measurement) in one compiled call, with the loop's record (the written voltages).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from .._validation import integer, real
from ..controllers.registry import builtin_kind
from ..controllers.openloop import openloop_step
from ..controllers.repetitive import off_kernel
from ..controllers.supervisor import Supervisor
from ..errors import SimulationError
from ..models._kernels import (
    N_PLANT_X,
    P_ADC_LSB,
    SC1,
    SC2,
    SQ,
    SX,
    fastest_rates,
    input_state,
    pack_plants,
    quantize,
    sensor_out,
)
from ..simulation import _kernels as _sk
from ..simulation.engine import (
    _RK4_MARGIN,
    FS_RANGE,
    X_LIMIT,
    _as_stage,
    _axes,
    _loop_for,
    _stack_padded,
    check_rate,
    coupling_gains,
    initial_state,
)
from .base import DeployError, InterfaceBase

__all__ = ["TwinInterface", "TwinBlock"]

_OPEN_LOOP = builtin_kind(openloop_step)
_NOISE_BLOCK = 4096
#: what :func:`_lockstep` returns when a period leaves the normal course of the Python loop it replaces
#: (a non-finite or out-of-range measurement or voltage, a failed plant period)
_LOCKSTEP_OFF = -1


@nb.njit(cache=True)
def _lockstep(kind, c, s, q, w, g, m, R, d, y_lo, y_hi, u_lo, u_hi, C, S, Q, W, G, M, P, Kf, RW, noise, dext, ua,
              buf, X, k0, dt, substeps, x_limit, oy, ou, ox, mon_idx, omon, out_y, out_u):
    """n = R.shape[0] periods of one axis in lockstep, as ``RealTimeLoop(realtime=False).run()`` does them
    with :meth:`TwinInterface.read` / :meth:`TwinInterface.write`: y_k = read(); u_k = the controller's
    step (repetitive stage, built-in kernel ``kind``, supervisor: ``KernelController.step``) + d[k]; write(u_k)
    (``RW``, ``C`` ... ``omon``: write's one-period arrays of the open-loop kernel). ``c, s, q, w, g, m``:
    the controller's parameter and state rows (states in place); ``R`` (n, 3) the reference and its
    derivatives, ``d`` (n,) the added voltage [V]; ``noise`` (n, 1) the twin's sensor noise of the periods.
    Returns (0, n), or (_LOCKSTEP_OFF, k) at the first period k that the Python loop would not run
    through as usual (it then stops on a limit, or the twin raises)."""
    n = R.shape[0]
    for k in range(n):
        y = quantize(sensor_out(P[0], X[0]) + noise[k, 0], P[0, P_ADC_LSB])
        out_y[k] = y
        if not math.isfinite(y) or y < y_lo or y > y_hi:
            return _LOCKSTEP_OFF, k
        r, rd, rdd = R[k, 0], R[k, 1], R[k, 2]
        u = _sk.controller_period(kind, c, s, q, w, g, m, y, r, rd, rdd, False, 0.0) + d[k]
        if not (u_lo <= u <= u_hi):
            return _LOCKSTEP_OFF, k
        out_u[k] = u
        RW[0, 0, 0] = u
        status, _ = _sk.closed_loop(_OPEN_LOOP, C, S, Q, W, G, M, P, Kf, RW, noise[k:k + 1], dext, ua, buf, X, k0 + k,
                                    dt, substeps, x_limit, oy, ou, ox, mon_idx, omon)
        if status != _sk.OK:
            return _LOCKSTEP_OFF, k
    return 0, n


class TwinBlock(NamedTuple):
    """what :meth:`TwinInterface.run` returns, one row per period, one column per axis"""

    y: np.ndarray
    """reading at the start of each period [m]"""
    u: np.ndarray
    """voltage held on each period [V] (after saturation, DAC, delay and slew)"""
    x: np.ndarray
    """true displacement at the start of each period [m]"""


class TwinInterface(InterfaceBase):
    """The digital twin (or any :class:`~piezostage.models.twin.Stage` / ``StageParams``) as a stage.

    ``fs`` [Hz] is the control rate the twin is stepped at (one period per ``write``), ``substeps``
    the RK4 steps per period (default: simulate's 10, or more where the plant's fastest dynamics need
    them at a low ``fs``; pass simulate's value to reproduce a run), ``axis`` one axis name or a tuple (then ``read`` returns
    and ``write`` takes n_axes values), ``seed`` the sensor-noise seed (the same stream as
    ``simulate(..., seed=seed)``), ``u0`` [V] the voltage at rest before the first write (default
    u_min), ``x0`` an optional (n_axes, 9) initial plant state. ``open()`` restarts from rest.
    After ``open()``: ``k`` periods done, ``x`` true displacements [m], ``u_applied`` voltages held on
    the last period [V], ``state`` the plant state (n_axes, 9).
    """

    def __init__(self, plant=None, *, fs: float, substeps: int | None = None, axis="x", seed: int = 0,
                 u0: float | None = None, x0=None):
        from ..models.twin import digital_twin
        from ..simulation.engine import DEFAULT_SUBSTEPS

        self.stage = digital_twin() if plant is None else _as_stage(plant)
        self.fs = real("fs", fs, low=FS_RANGE[0], high=FS_RANGE[1])
        self.dt = 1.0 / self.fs
        self.axes = _axes(axis)
        true = {a: self.stage.true_params(a) for a in self.axes}
        self._P = pack_plants([true[a] for a in self.axes], self.stage.realism)
        if substeps is None:  # simulate's default, raised where the plant is too fast for it at a low fs
            rate = float(np.max(fastest_rates(self._P)))
            substeps = max(DEFAULT_SUBSTEPS, math.ceil(rate / self.fs / _RK4_MARGIN))
        self.substeps = integer("substeps", substeps, low=1, high=1000)
        self.n_axes = len(self.axes)
        self.seed = integer("seed", seed, low=0)
        self._single = isinstance(axis, str)
        check_rate(self.fs, self.substeps, self._P)
        self._Kf = coupling_gains(self.stage, self.axes, true)
        self._u_init = np.array([true[a].u_min if u0 is None else real("u0", u0) for a in self.axes])
        self._x0 = x0
        initial_state(self._P, self._u_init, x0)  # checks x0 now, not at open()
        self._noise_rms = self.stage.realism.noise_rms
        # load the compiled kernels now, not in the first control period (one period, then forgotten)
        self.open()
        self.read()
        self.write(self._u_init[0] if self._single else self._u_init)
        self._open = False

    # -- protocol -----------------------------------------------------------------------------------
    def open(self) -> None:
        """(re)start from the initial state: plant at rest (or ``x0``), amplifier on u0, noise stream reseeded"""
        n = self.n_axes
        P = self._P
        self._X = initial_state(P, self._u_init, self._x0)  # exactly simulate()'s start
        self._ua = self._u_init.copy()
        self._buf = input_state(P, self._u_init)
        self._rng = np.random.default_rng(self.seed)
        self._noise = np.zeros((0, n))
        self._block = -1
        self._k = 0
        self._y = np.full(n, np.nan)
        # one-period work arrays of the simulator's loop (the open-loop kernel outputs R[0, i, 0] as u)
        self._C = np.zeros((n, 1))
        self._S = np.zeros((n, 1))
        off = Supervisor.off()  # the twin itself is not supervised: the loop's controller is
        self._Q = np.stack([off.pack(self.fs)] * n)
        self._W = np.stack([off.state0()] * n)
        g_off, m_off = off_kernel()  # the voltages pass unmodified
        self._G = np.stack([g_off] * n)
        self._M = np.stack([m_off] * n)
        self._R = np.full((1, n, 3), np.nan)
        self._dext = np.zeros((1, n))
        self._out_y = np.empty((1, n))
        self._out_u = np.empty((1, n))
        self._out_x = np.empty((1, n, N_PLANT_X))
        self._mon_idx = np.zeros(0, dtype=np.int64)
        self._out_mon = np.empty((1, n, 0))
        self._open = True

    def _noise_row(self, k):
        b, j = divmod(k, _NOISE_BLOCK)
        if b != self._block:  # draws in blocks: the same stream as simulate's one (n_steps, n_axes) draw
            self._block = b
            self._noise = (self._rng.standard_normal((_NOISE_BLOCK, self.n_axes)) * self._noise_rms
                           if self._noise_rms > 0 else np.zeros((_NOISE_BLOCK, self.n_axes)))
        return self._noise[j]

    def read(self):
        """measured displacement y_k [m] at t_k (float for one axis, (n_axes,) array for several)"""
        if not self._open:
            raise DeployError("TwinInterface.read() before open()")
        noise = self._noise_row(self._k)
        P, X = self._P, self._X
        for i in range(self.n_axes):
            self._y[i] = quantize(sensor_out(P[i], X[i]) + noise[i], P[i, P_ADC_LSB])
        return float(self._y[0]) if self._single else self._y.copy()

    def write(self, u) -> None:
        """apply u_k [V] and advance the plant one control period

        ``u``: the voltage(s) [V].
        """
        if not self._open:
            raise DeployError("TwinInterface.write() before open()")
        if self._single:
            self._R[0, 0, 0] = u
        else:
            self._R[0, :, 0] = np.asarray(u, dtype=float).reshape(self.n_axes)
        noise = self._noise_row(self._k)
        status, _ = _sk.closed_loop(_OPEN_LOOP, self._C, self._S, self._Q, self._W, self._G, self._M, self._P,
                                    self._Kf, self._R,
                                    noise[None, :],
                                    self._dext, self._ua, self._buf, self._X, self._k, self.dt, self.substeps,
                                    X_LIMIT, self._out_y, self._out_u, self._out_x, self._mon_idx, self._out_mon)
        if status != _sk.OK:
            raise SimulationError(f"twin failed in period {self._k} (t = {self._k * self.dt:.6g} s): "
                                  f"{_sk.STATUS_TEXT[status]}")
        self._k += 1

    def close(self) -> None:
        self._open = False

    # -- many periods in one call -------------------------------------------------------------------
    def _noise_rows(self, k: int, n: int) -> np.ndarray:
        rows = np.empty((n, self.n_axes))
        j = 0
        while j < n:
            b, off = divmod(k + j, _NOISE_BLOCK)
            self._noise_row(k + j)  # draws block b if needed
            m = min(n - j, _NOISE_BLOCK - off)
            rows[j:j + m] = self._noise[off:off + m]
            j += m
        return rows

    def run(self, values, *, controllers=None, derivatives=None) -> TwinBlock:
        """Advance ``len(values)`` control periods in one call of the simulator's compiled loop.

        Open loop (``controllers=None``): ``values`` (n, n_axes) are the voltages u_k [V]; the result
        equals n periods of ``read(); write(values[k])``. Closed loop: ``controllers`` is one
        :class:`~piezostage.controllers.base.KernelController` per axis (one kernel for all axes) and
        ``values`` (n, n_axes) the references r_k [m] (their derivatives derived by the kernels); the
        result equals n periods of ``y = read(); write([c.step(y_i, r_i) ...])``, and the controllers
        are left in their final state. For one axis, ``values`` may be 1-D. ``derivatives`` (n,
        n_axes, 2): the references' first and second derivatives [m/s, m/s^2] where known (NaN: derived
        by the kernel), e.g. zeros for a step command whose derivatives the kernel would otherwise
        estimate as a spike.
        """
        if not self._open:
            raise DeployError("TwinInterface.run() before open()")
        v = np.asarray(values, dtype=float)
        if v.ndim == 1 and self.n_axes == 1:
            v = v[:, None]
        if v.ndim != 2 or v.shape[1] != self.n_axes:
            raise DeployError(f"values must be (n, {self.n_axes}) for the axes {self.axes}, got shape {v.shape}")
        n = v.shape[0]
        if n == 0:
            z = np.empty((0, self.n_axes))
            return TwinBlock(z, z.copy(), z.copy())
        if not np.all(np.isfinite(v)):
            raise DeployError("values must be finite")
        R = np.full((n, self.n_axes, 3), np.nan)
        R[:, :, 0] = v
        if derivatives is not None:
            d = np.asarray(derivatives, dtype=float)
            if d.shape != (n, self.n_axes, 2):
                raise DeployError(f"derivatives must be (n, {self.n_axes}, 2) = {(n, self.n_axes, 2)}, got shape {d.shape}")
            R[:, :, 1:] = d
        if controllers is None:
            step, loop, C, S, Q, W, G, M = (_OPEN_LOOP, _sk.closed_loop, self._C, self._S, self._Q, self._W,
                                            self._G, self._M)
        else:
            ctrls = list(controllers)
            if len(ctrls) != self.n_axes or len({c.kernel.step for c in ctrls}) != 1:
                raise DeployError(f"controllers must be {self.n_axes} controller(s) of one kernel, one per axis")
            if any(abs(c.dt - self.dt) > 1e-9 * self.dt for c in ctrls):
                raise DeployError(f"the controllers run at {1 / ctrls[0].dt:g} Hz but the twin at {self.fs:g} Hz")
            step, loop = _loop_for(ctrls[0].kernel.step, _sk.closed_loop, _sk.closed_loop_custom)
            C = _stack_padded([c.kernel.params for c in ctrls])
            S = _stack_padded([c._state for c in ctrls])  # the controllers' live state, copied back below
            Q = np.ascontiguousarray(np.stack([c.supervisor_kernel[0] for c in ctrls]))
            W = np.ascontiguousarray(np.stack([c._w for c in ctrls]))  # the supervisors' live state
            G = _stack_padded([c.repetitive_kernel[0] for c in ctrls])
            M = _stack_padded([c._m for c in ctrls])  # the repetitive stages' live state
        noise = self._noise_rows(self._k, n)
        out_y, out_u = np.empty((n, self.n_axes)), np.empty((n, self.n_axes))
        out_x = np.empty((n, self.n_axes, N_PLANT_X))
        status, k_fail = loop(step, C, S, Q, W, G, M, self._P, self._Kf, R, noise, np.zeros((n, self.n_axes)),
                              self._ua, self._buf, self._X, self._k, self.dt, self.substeps, X_LIMIT, out_y, out_u,
                              out_x, self._mon_idx, np.empty((n, self.n_axes, 0)))
        if controllers is not None:
            for c, row, wrow, mrow in zip(ctrls, S, W, M):
                c._load_state(row, wrow, mrow)
        done = (k_fail - self._k) if status != _sk.OK else n
        if done > 0:
            self._out_u[0] = out_u[done - 1]
        self._k += done
        if status != _sk.OK:
            raise SimulationError(f"twin failed in period {k_fail} (t = {k_fail * self.dt:.6g} s): "
                                  f"{_sk.STATUS_TEXT[status]}")
        x = out_x[:, :, SX] + out_x[:, :, SQ] + out_x[:, :, SC1] + out_x[:, :, SC2]
        return TwinBlock(out_y, out_u, x)

    # -- a lockstep loop in one call ---------------------------------------------------------------
    def lockstep(self, controller, reference, added=None, *, bounds=None):
        """The record of ``RealTimeLoop(controller, self, reference, fs, n / fs, realtime=False).run()``
        (after ``open()``): (y, u) (n,) [m] and [V], the measurements and the written voltages, computed
        in one compiled call, or None when that loop would leave its usual course (a safety limit, a
        non-finite value, a failed period: run the loop itself then; the twin is left in an undefined
        state).

        ``controller``: a :class:`~piezostage.controllers.base.KernelController` of a built-in kernel,
        one axis, at the twin's rate (else a DeployError); it is reset first and left in its final
        state. ``reference`` (n, 3): r [m] and its derivatives (NaN: derived by the kernel), as
        :class:`~piezostage.deploy.loop.RealTimeLoop` samples it; ``added`` (n,): a voltage [V] added to
        the controller's output (:class:`~piezostage.analysis.measure.InjectedController`), None for 0;
        ``bounds``: the loop's ``SafetyLimits.bounds()`` (None: no limits).
        """
        if not self._open:
            raise DeployError("TwinInterface.lockstep() before open()")
        kind = builtin_kind(getattr(getattr(controller, "kernel", None), "step", None))
        if self.n_axes != 1 or kind < 0 or not hasattr(controller, "_load_state"):
            raise DeployError("lockstep needs one axis and a controller of a built-in kernel")
        if abs(controller.dt - self.dt) > 1e-9 * self.dt:
            raise DeployError(f"the controller runs at {1 / controller.dt:g} Hz but the twin at {self.fs:g} Hz")
        R = np.ascontiguousarray(reference, dtype=float)
        n = R.shape[0]
        if R.shape != (n, 3):
            raise DeployError(f"reference must be (n, 3) (r, r_dot, r_ddot), got shape {R.shape}")
        d = np.zeros(n) if added is None else np.ascontiguousarray(added, dtype=float)
        if d.shape != (n,):
            raise DeployError(f"added must be ({n},), got shape {d.shape}")
        y_lo, y_hi, u_lo, u_hi = (-math.inf, math.inf, -math.inf, math.inf) if bounds is None else bounds
        controller.reset()
        s, w, m = controller._state.copy(), controller._w.copy(), controller._m.copy()
        q, g = np.array(controller.supervisor_kernel[0]), np.array(controller.repetitive_kernel[0])  # writable
        out_y, out_u = np.empty(n), np.empty(n)
        status, k = _lockstep(kind, np.array(controller.kernel.params, dtype=float), s, q, w, g, m, R, d,
                              float(y_lo), float(y_hi), float(u_lo), float(u_hi), self._C, self._S, self._Q, self._W,
                              self._G, self._M, self._P, self._Kf, self._R, self._noise_rows(self._k, n), self._dext,
                              self._ua, self._buf, self._X, self._k, self.dt, self.substeps, X_LIMIT, self._out_y,
                              self._out_u, self._out_x, self._mon_idx, self._out_mon, out_y, out_u)
        self._k += k
        if status != 0:
            return None
        controller._load_state(s, w, m)
        return out_y, out_u

    # -- inspection ---------------------------------------------------------------------------------
    @property
    def k(self) -> int:
        """control periods completed"""
        return self._k

    @property
    def u_applied(self) -> np.ndarray:
        """voltage held on the last completed period [V] (after saturation, DAC, delay, slew), (n_axes,)"""
        return self._out_u[0].copy()

    @property
    def state(self) -> np.ndarray:
        """plant state (n_axes, 9) now"""
        return self._X.copy()

    @property
    def x(self) -> np.ndarray:
        """true displacement at the sensor point now [m], (n_axes,)"""
        X = self._X
        return X[:, SX] + X[:, SQ] + X[:, SC1] + X[:, SC2]

    def __repr__(self):
        return f"TwinInterface({self.stage.name!r}, fs={self.fs:g}, axes={self.axes}, substeps={self.substeps})"
