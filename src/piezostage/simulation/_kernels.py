"""The fused sampled-data loop: plant (RK4 under zero-order hold) + controller kernel, compiled.

The controller is any compiled function ``step(p, s, y, r, r_dot, r_ddot) -> u`` that reads its
packed parameters ``p`` and updates its state ``s`` in place (see ``controllers.base``). Built-in
kernels are selected by an integer kind (``controllers._dispatch``, generated from the registry), so that the loop is compiled
once and cached on disk; other kernels are passed as functions to the uncached twin of the loop. The loop
never raises: it returns ``(status, step)`` and the Python boundary turns a non-zero status into a
:class:`~piezostage.errors.SimulationError`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba import types
from numba.extending import overload

from ..controllers._dispatch import step_builtin
from ..controllers.supervisor import supervise, watched_value
from ..models._kernels import (N_INPUT_S, N_PLANT_X, P_ADC_LSB, P_DAC_LSB, P_DELAY, P_SLEW, SC1, SC2, SQ, SX,
                               input_hysteresis, plant_rhs, quantize, rk4_axis, sensor_out)
from ..models.params import IDX

OK = 0
NONFINITE_CONTROL = 1
NONFINITE_STATE = 2
DIVERGED = 3
STATUS_TEXT = {
    OK: "ok",
    NONFINITE_CONTROL: "the controller returned a non-finite voltage",
    NONFINITE_STATE: "the plant state became non-finite",
    DIVERGED: "the plant diverged (|x| beyond the divergence limit)",
}

_UMIN, _UMAX = IDX["u_min"], IDX["u_max"]


@nb.njit(cache=True, inline="always")
def _input_chain(p, u, k, buf, hold, dt):
    """saturation, DAC quantisation, delay and slew of the commanded voltage; returns the held voltage"""
    if u < p[_UMIN]:
        u = p[_UMIN]
    elif u > p[_UMAX]:
        u = p[_UMAX]
    u = quantize(u, p[P_DAC_LSB])
    d = int(p[P_DELAY])
    if d > 0:
        j = k % d
        ua = buf[j]
        buf[j] = u
    else:
        ua = u
    slew = p[P_SLEW]
    if slew > 0.0:
        lim = slew * dt
        if ua > hold + lim:
            ua = hold + lim
        elif ua < hold - lim:
            ua = hold - lim
    return ua


def _invoke(step, p, s, y, r, r_dot, r_ddot):  # pragma: no cover - replaced by the overload in compiled code
    raise NotImplementedError


@overload(_invoke, inline="always")
def _invoke_overload(step, p, s, y, r, r_dot, r_ddot):
    """an integer ``step`` selects a built-in kernel (cacheable); a function is called directly"""
    if isinstance(step, types.Integer):
        return lambda step, p, s, y, r, r_dot, r_ddot: step_builtin(step, p, s, y, r, r_dot, r_ddot)
    return lambda step, p, s, y, r, r_dot, r_ddot: step(p, s, y, r, r_dot, r_ddot)


def _closed_loop(step, C, S, Q, W, P, Kf, R, noise, dext, ua, buf, X, k0, dt, substeps, x_limit,
                out_y, out_u, out_x, mon_idx, out_mon):
    """Run n_steps = R.shape[0] control periods for n_ax = P.shape[0] coupled axes.

    C, S: controller params/state per axis (rows); Q, W: supervisor params/state per axis (rows, W in
    place: the supervisor runs after the controller, ``controllers.supervisor``). P: packed plant rows. Kf: coupling force gains
    [N/m] (force on i = sum_j Kf[i, j] x_j). R: (n_steps, n_ax, 3) reference and derivatives.
    noise, dext: (n_steps, n_ax) sensor noise [m] and external force [N]. ua (n_ax,): held DAC
    voltage and buf (n_ax, N_INPUT_S): input chain state (delay line, input play operators; see
    ``models._kernels.input_state``), both carried in place across calls; k0: global index of
    the first step (runs may be split into chunks). X: (n_ax, N_PLANT_X) plant state, in place. Outputs per step k (at t_k): out_y measured
    output, out_u voltage held on [t_k, t_k+1), out_x plant state, out_mon selected controller states.
    Returns (status, step index).
    """
    n_steps = R.shape[0]
    n_ax = P.shape[0]
    n_mon = mon_idx.shape[0]
    h = dt / substeps
    nx = N_PLANT_X
    k1 = np.empty((n_ax, nx))
    k2 = np.empty((n_ax, nx))
    k3 = np.empty((n_ax, nx))
    k4 = np.empty((n_ax, nx))
    Xt = np.empty((n_ax, nx))
    force = np.empty(n_ax)
    ue = np.empty(n_ax)
    coupled = False
    for i in range(n_ax):
        for j in range(n_ax):
            if Kf[i, j] != 0.0:
                coupled = True
    for k in range(n_steps):
        # sample, control, hold
        for i in range(n_ax):
            y = quantize(sensor_out(P[i], X[i]) + noise[k, i], P[i, P_ADC_LSB])
            out_y[k, i] = y
            for j in range(nx):
                out_x[k, i, j] = X[i, j]
            u = _invoke(step, C[i], S[i], y, R[k, i, 0], R[k, i, 1], R[k, i, 2])
            u = supervise(Q[i], W[i], y, R[k, i, 0], u, watched_value(Q[i], S[i]))
            if not math.isfinite(u):
                return NONFINITE_CONTROL, k0 + k
            ua[i] = _input_chain(P[i], u, k0 + k, buf[i], ua[i], dt)
            ue[i] = input_hysteresis(P[i], ua[i], buf[i])
            out_u[k, i] = ua[i]
            for j in range(n_mon):
                out_mon[k, i, j] = S[i, mon_idx[j]]
        # integrate the continuous plant over [t_k, t_k+1) with RK4 substeps
        if not coupled:
            for i in range(n_ax):
                rk4_axis(P[i], X[i], ue[i], dext[k, i], h, substeps)
        for _ in range(substeps if coupled else 0):
            for stage in range(4):
                if stage == 0:
                    src = X
                else:
                    src = Xt
                for i in range(n_ax):
                    f = dext[k, i]
                    if coupled:
                        for j in range(n_ax):
                            if Kf[i, j] != 0.0:
                                f += Kf[i, j] * (src[j, SX] + src[j, SQ] + src[j, SC1] + src[j, SC2])
                    force[i] = f
                for i in range(n_ax):
                    if stage == 0:
                        plant_rhs(P[i], X[i], ue[i], force[i], k1[i])
                    elif stage == 1:
                        plant_rhs(P[i], Xt[i], ue[i], force[i], k2[i])
                    elif stage == 2:
                        plant_rhs(P[i], Xt[i], ue[i], force[i], k3[i])
                    else:
                        plant_rhs(P[i], Xt[i], ue[i], force[i], k4[i])
                for i in range(n_ax):
                    for j in range(nx):
                        if stage == 0:
                            Xt[i, j] = X[i, j] + 0.5 * h * k1[i, j]
                        elif stage == 1:
                            Xt[i, j] = X[i, j] + 0.5 * h * k2[i, j]
                        elif stage == 2:
                            Xt[i, j] = X[i, j] + h * k3[i, j]
            for i in range(n_ax):
                for j in range(nx):
                    X[i, j] += h / 6.0 * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j])
        for i in range(n_ax):
            for j in range(nx):
                if not math.isfinite(X[i, j]):
                    return NONFINITE_STATE, k0 + k
            if abs(X[i, SX]) > x_limit:
                return DIVERGED, k0 + k
    return OK, k0 + n_steps


def _closed_loop_batch(step, C, S, Q, W, P, R, noise, u0, X, dt, substeps, x_limit, chunk, out_x, out_u, status):
    """Batched single-axis loop over n_b plants (no cross-coupling), shared reference.

    Structure of arrays: P (n_p, n_b), X (N_PLANT_X, n_b), noise (n_steps, n_b), outputs
    out_x / out_u (n_steps, n_b) true displacement and held voltage. Controllers C, S and supervisors Q, W (in
    place) are (n_b, .) rows.
    Threads take chunks of ``chunk`` plants; inside a chunk the time loop is outermost and the plants
    innermost. ``status`` (2, n_b) receives (code, step) per plant.
    """
    n_steps = R.shape[0]
    n_p, n_b = P.shape
    nx = N_PLANT_X
    h = dt / substeps
    n_chunks = (n_b + chunk - 1) // chunk
    for c in nb.prange(n_chunks):
        lo = c * chunk
        hi = min(n_b, lo + chunk)
        m = hi - lo
        Pc = np.empty((m, n_p))
        Xc = np.empty((m, nx))
        for b in range(m):
            for j in range(n_p):
                Pc[b, j] = P[j, lo + b]
            for j in range(nx):
                Xc[b, j] = X[j, lo + b]
        ua = np.empty(m)
        buf = np.empty((m, N_INPUT_S))
        alive = np.ones(m, dtype=np.bool_)
        for b in range(m):
            ua[b] = u0[lo + b]
            for j in range(N_INPUT_S):
                buf[b, j] = u0[lo + b]
            status[0, lo + b] = OK
            status[1, lo + b] = n_steps
        for k in range(n_steps):
            for b in range(m):
                if not alive[b]:
                    out_x[k, lo + b] = np.nan
                    out_u[k, lo + b] = np.nan
                    continue
                p = Pc[b]
                s = Xc[b]
                out_x[k, lo + b] = s[SX] + s[SQ] + s[SC1] + s[SC2]
                y = quantize(sensor_out(p, s) + noise[k, lo + b], p[P_ADC_LSB])
                u = _invoke(step, C[lo + b], S[lo + b], y, R[k, 0], R[k, 1], R[k, 2])
                u = supervise(Q[lo + b], W[lo + b], y, R[k, 0], u, watched_value(Q[lo + b], S[lo + b]))
                if not math.isfinite(u):
                    status[0, lo + b] = NONFINITE_CONTROL
                    status[1, lo + b] = k
                    alive[b] = False
                    out_u[k, lo + b] = np.nan
                    continue
                ua[b] = _input_chain(p, u, k, buf[b], ua[b], dt)
                out_u[k, lo + b] = ua[b]
                rk4_axis(p, s, input_hysteresis(p, ua[b], buf[b]), 0.0, h, substeps)
                bad = False
                for j in range(nx):
                    if not math.isfinite(s[j]):
                        bad = True
                if bad:
                    status[0, lo + b] = NONFINITE_STATE
                    status[1, lo + b] = k
                    alive[b] = False
                elif abs(s[SX]) > x_limit:
                    status[0, lo + b] = DIVERGED
                    status[1, lo + b] = k
                    alive[b] = False
        for b in range(m):
            for j in range(nx):
                X[j, lo + b] = Xc[b, j]
    return 0


#: the loops for built-in kernels (``step`` = integer kind): compiled once, cached on disk
closed_loop = nb.njit(cache=True)(_closed_loop)
closed_loop_batch = nb.njit(cache=True, parallel=True)(_closed_loop_batch)
#: the same loops for user kernels passed as functions (not cacheable across processes)
closed_loop_custom = nb.njit(cache=False)(_closed_loop)
closed_loop_batch_custom = nb.njit(cache=False, parallel=True)(_closed_loop_batch)
