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

from ..controllers import _lanes
from ..controllers._dispatch import step_builtin
from ..controllers.repetitive import RC_PARAMS, repeat
from ..controllers.supervisor import supervise, watched_value
from ..models._kernels import (N_INPUT_S, N_PLANT_P, N_PLANT_X, P_ADC_LSB, P_DAC_LSB, P_DELAY, P_SLEW, SC1, SC2, SQ, SX,
                               input_hysteresis, plant_deriv, plant_rhs, quantize, rk4_axis, sensor_out, x_true)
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


def _closed_loop(step, C, S, Q, W, G, M, P, Kf, R, noise, dext, ua, buf, X, k0, dt, substeps, x_limit,
                out_y, out_u, out_x, mon_idx, out_mon):
    """Run n_steps = R.shape[0] control periods for n_ax = P.shape[0] coupled axes.

    C, S: controller params/state per axis (rows); Q, W: supervisor params/state per axis (rows, W in
    place: the supervisor runs after the controller, ``controllers.supervisor``); G, M: repetitive-stage
    params/state per axis (rows, M in place: it modifies the reference before the controller,
    ``controllers.repetitive``). P: packed plant rows. Kf: coupling force gains
    [N/m] (force on i = sum_j Kf[i, j] x_j). R: (n_steps, n_ax, 3) reference and derivatives, or
    (n_steps, n_ax, 4) with a voltage [V] added to the controller's output (before the supervisor).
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
            rc = repeat(G[i], M[i], y, R[k, i, 0], R[k, i, 1], R[k, i, 2])
            u = _invoke(step, C[i], S[i], y, rc, R[k, i, 1], R[k, i, 2])
            if R.shape[2] > 3:
                u += R[k, i, 3]  # a voltage feedforward added to the controller's output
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


#: lanes of one vector block of the batched loop (``controllers._lane_gen``)
LANES = _lanes.LANES
_RC_ON = RC_PARAMS["ON"]
#: rows of a vector block: the packed plant column, the plant state, the input voltage the plant
#: sees, the four RK4 stage derivatives
_RX = N_PLANT_P
_RU = _RX + N_PLANT_X
_RK = _RU + 1
N_BLOCK_ROWS = _RK + 4 * N_PLANT_X

# ``_column(L, i, b)``: the packed plant column of lane b of block i as a tuple (register values, no array
# view: a view inside the lane loop costs reference counting calls that stop the vectoriser); generated
# for N_PLANT_P entries
_ns: dict = {}
exec("def _column(L, i, b):\n    return (" + ", ".join(f"L[i, {j}, b]" for j in range(N_PLANT_P)) + ",)\n", _ns)
_column = nb.njit(inline="always")(_ns.pop("_column"))  # inlined into the cached loop


@nb.njit(cache=True, inline="always")
def _stage0(L, i, b, dst):
    """the first RK4 stage of lane b: the derivative at the state into rows dst.."""
    a = plant_deriv(_column(L, i, b), L[i, _RX, b], L[i, _RX + 1, b], L[i, _RX + 2, b], L[i, _RX + 3, b],
                    L[i, _RX + 4, b], L[i, _RX + 5, b], L[i, _RX + 6, b], L[i, _RX + 7, b], L[i, _RX + 8, b],
                    L[i, _RU, b], 0.0)
    for j in range(N_PLANT_X):
        L[i, dst + j, b] = a[j]


@nb.njit(cache=True, inline="always")
def _stage(L, i, b, co, src, dst):
    """one RK4 stage of lane b: the derivative at state + co * (the derivative in rows src..) into rows dst.."""
    a = plant_deriv(_column(L, i, b), L[i, _RX, b] + co * L[i, src, b], L[i, _RX + 1, b] + co * L[i, src + 1, b],
                    L[i, _RX + 2, b] + co * L[i, src + 2, b], L[i, _RX + 3, b] + co * L[i, src + 3, b],
                    L[i, _RX + 4, b] + co * L[i, src + 4, b], L[i, _RX + 5, b] + co * L[i, src + 5, b],
                    L[i, _RX + 6, b] + co * L[i, src + 6, b], L[i, _RX + 7, b] + co * L[i, src + 7, b],
                    L[i, _RX + 8, b] + co * L[i, src + 8, b], L[i, _RU, b], 0.0)
    for j in range(N_PLANT_X):
        L[i, dst + j, b] = a[j]


@nb.njit(cache=True, inline="always")
def _rk4_lanes(L, i, h, substeps):
    """``substeps`` RK4 steps of length h [s] of the LANES plants of vector block i: stage by stage, the
    lanes innermost (short independent bodies, vectorised and overlapped), branch-free; the arithmetic
    of ``models._kernels.rk4_axis`` (bitwise the same)"""
    hh = 0.5 * h
    h6 = h / 6.0
    k1, k2, k3, k4 = _RK, _RK + N_PLANT_X, _RK + 2 * N_PLANT_X, _RK + 3 * N_PLANT_X
    for _ in range(substeps):
        for b in range(LANES):
            _stage0(L, i, b, k1)
        for b in range(LANES):
            _stage(L, i, b, hh, k1, k2)
        for b in range(LANES):
            _stage(L, i, b, hh, k2, k3)
        for b in range(LANES):
            _stage(L, i, b, h, k3, k4)
        for b in range(LANES):
            for j in range(N_PLANT_X):
                L[i, _RX + j, b] = L[i, _RX + j, b] + h6 * (L[i, k1 + j, b] + 2.0 * L[i, k2 + j, b]
                                                            + 2.0 * L[i, k3 + j, b] + L[i, k4 + j, b])


def _lane_rows(step):  # pragma: no cover - replaced by the overload in compiled code
    raise NotImplementedError


@overload(_lane_rows, inline="always")
def _lane_rows_overload(step):
    """the block rows of a built-in kernel's lane form (``controllers._lanes.lane_rows``); none for a function"""
    if isinstance(step, types.Integer):
        return lambda step: _lanes.lane_rows(step)
    return lambda step: (-1, -1, -1, -1, -1, -1, -1, -1)


def _step_lanes(step, F, n):  # pragma: no cover - replaced by the overload in compiled code
    raise NotImplementedError


@overload(_step_lanes, inline="always")
def _step_lanes_overload(step, F, n):
    if isinstance(step, types.Integer):
        return lambda step, F, n: _lanes.step_lanes(step, F, n)
    return lambda step, F, n: None


@nb.njit(cache=True, inline="always")
def _use_lanes(rows, C, S, Q, W, G):
    """whether the batch runs the lane forms of the controller and the supervisor: the kernel has one,
    the rows have the sizes it was generated for, no repetitive stage is on"""
    if rows[0] < 0 or S.shape[1] != rows[0]:
        return False
    if Q.shape[1] != _lanes.SUP_NQ or W.shape[1] != _lanes.SUP_NW:
        return False
    for g in range(G.shape[0]):
        if G.shape[1] > _RC_ON and G[g, _RC_ON] != 0.0:
            return False
    return True


@nb.njit(cache=True, inline="always")
def _lanes_save(F, ln, n_s, n_w, S, W, g):
    """lane ln's controller and supervisor states back into the rows S[g], W[g]"""
    for j in range(n_s):
        S[g, j] = F[(_lanes.CTRL_S + j) * LANES + ln]
    for j in range(n_w):
        W[g, j] = F[(_lanes.SUP_W + j) * LANES + ln]


#: per-draw metric accumulators of the batched loop (rows of ``acc``), over the samples k >= w0:
#: number of samples, Neumaier sum of e^2 (and its compensation), max |e|, samples at a voltage
#: limit, the previous held voltage, Welford mean and M2 of the voltage increments
A_N, A_SE2, A_CE2, A_EMAX, A_NSAT, A_UPREV, A_DMEAN, A_DM2 = range(8)
N_ACC = 8


def _closed_loop_batch(step, C, S, Q, W, G, M, P, R, noise, ua, buf, X, k0, dt, substeps, x_limit, chunk,
                       out_x, out_u, status, w0, sat_tol, acc):
    """Batched single-axis loop over n_b plants (no cross-coupling), shared reference: time-major,
    structure of arrays, the draws innermost.

    P (n_p, n_b) packed plant columns; X (N_PLANT_X, n_b) plant state, ua (n_b,) held DAC voltage
    and buf (n_b, N_INPUT_S) input chain state, all carried in place across calls (a run may be
    split in time blocks; k0 is the global index of the block's first step); controllers C, S and
    supervisors Q, W and repetitive stages G, M (in place) are (n_b, .) rows. R (n_steps, 3) reference,
    noise (n_steps, n_b).
    ``status`` (2, n_b), in place: (code, step) per plant; a plant whose code is not OK is not
    simulated any more (its state is then meaningless). Outputs: out_x / out_u (n_steps, n_b) true
    displacement and held voltage (NaN once failed), or 0 rows to record nothing; ``acc``
    (N_ACC, n_b), in place: the metrics over the global steps k >= w0 (w0 < 0: none).

    Threads take chunks of ``chunk`` plants. Per control period, the sampling and the input chain run
    lane by lane; the controller and the supervisor run block by block in their lane forms
    (``controllers._lanes``, generated from the scalar kernels' source: selects, vectorised), or lane
    by lane (scalar kernels) for a kernel without one, a user kernel or an active repetitive stage;
    the RK4 substeps then run with the lanes innermost over the SoA columns, branch-free (selects),
    so that LLVM vectorises them. Every operation is the scalar path's, in the same order: the results are
    bitwise those of :func:`closed_loop` (no fastmath; division by zero gives inf instead of raising).
    """
    n_steps = R.shape[0]
    n_p, n_b = P.shape
    nx = N_PLANT_X
    h = dt / substeps
    record = out_x.shape[0] > 0
    n_chunks = (n_b + chunk - 1) // chunk
    rows = _lane_rows(step)
    lanes_on = _use_lanes(rows, C, S, Q, W, G)
    n_s, c_live, c_ret, c_y, c_r, c_rd, c_rdd, c_p = rows
    for c in nb.prange(n_chunks):
        lo = c * chunk
        m = min(n_b, lo + chunk) - lo
        n_blk = (m + LANES - 1) // LANES
        # the chunk's lanes in vector blocks (padding lanes: copies of the chunk's first plant, never read)
        L = np.empty((n_blk, N_BLOCK_ROWS, LANES))
        Pc = np.empty((m, n_p))
        for i in range(n_blk):
            for b in range(LANES):
                g = lo + i * LANES + b if i * LANES + b < m else lo
                for j in range(n_p):
                    L[i, j, b] = P[j, g]
                for j in range(nx):
                    L[i, _RX + j, b] = X[j, g]
                L[i, _RU, b] = 0.0
        for b in range(m):
            for j in range(n_p):
                Pc[b, j] = P[j, lo + b]
        # the lane forms' block of the chunk (controllers._lanes): supervisor, controller state and parameters
        n_cb = c_p + C.shape[1] if lanes_on else 1
        CB = np.zeros((n_blk, n_cb * LANES))
        if lanes_on:
            for i in range(n_blk):
                for b in range(LANES):
                    g = lo + i * LANES + b if i * LANES + b < m else lo
                    for j in range(_lanes.SUP_NQ):
                        CB[i, (_lanes.SUP_Q + j) * LANES + b] = Q[g, j]
                    for j in range(_lanes.SUP_NW):
                        CB[i, (_lanes.SUP_W + j) * LANES + b] = W[g, j]
                    for j in range(n_s):
                        CB[i, (_lanes.CTRL_S + j) * LANES + b] = S[g, j]
                    for j in range(C.shape[1]):
                        CB[i, (c_p + j) * LANES + b] = C[g, j]
        xs = np.empty(nx)
        xtl = np.empty(m)
        for k in range(n_steps):
            kg = k0 + k
            if lanes_on:
                # sample lane by lane; control and supervise block by block (the lane forms, vectorised);
                # hold lane by lane. Every lane runs the kernels (the lanes without a live draw on
                # values never read back)
                for b in range(m):
                    g = lo + b
                    i, ln = b // LANES, b % LANES
                    if status[0, g] != OK:
                        if record:
                            out_x[k, g] = np.nan
                            out_u[k, g] = np.nan
                        continue
                    xt, y = _sample(L, i, ln, Pc[b], xs, noise[k, g])
                    xtl[b] = xt
                    if record:
                        out_x[k, g] = xt
                    CB[i, c_y * LANES + ln] = y
                    CB[i, _lanes.SUP_Y * LANES + ln] = y
                for i in range(n_blk):
                    F = CB[i]
                    for b in range(LANES):
                        F[c_live * LANES + b] = 1.0
                        F[_lanes.WATCH_LIVE * LANES + b] = 1.0
                        F[_lanes.SUP_LIVE * LANES + b] = 1.0
                        F[c_r * LANES + b] = R[k, 0]
                        F[c_rd * LANES + b] = R[k, 1]
                        F[c_rdd * LANES + b] = R[k, 2]
                        F[_lanes.SUP_R * LANES + b] = R[k, 0]
                    _step_lanes(step, F, LANES)
                    _lanes.watched_lanes(F, LANES)
                    for b in range(LANES):
                        F[_lanes.SUP_U * LANES + b] = F[c_ret * LANES + b]
                        F[_lanes.SUP_WATCHED * LANES + b] = F[_lanes.WATCH_RET * LANES + b]
                    _lanes.supervise_lanes(F, LANES)
                for b in range(m):
                    g = lo + b
                    i, ln = b // LANES, b % LANES
                    if status[0, g] != OK:
                        continue
                    p = Pc[b]
                    u = CB[i, _lanes.SUP_RET * LANES + ln]
                    if not math.isfinite(u):
                        status[0, g] = NONFINITE_CONTROL
                        status[1, g] = kg
                        if record:
                            out_u[k, g] = np.nan
                        _park(L, i, ln)
                        _lanes_save(CB[i], ln, n_s, _lanes.SUP_NW, S, W, g)
                        continue
                    _hold(L, i, ln, p, u, kg, buf, ua, g, dt, record, out_u, k, w0, acc, xtl[b] - R[k, 0], sat_tol)
            else:
                # sample, control, supervise, hold: lane by lane (scalar kernels)
                for b in range(m):
                    g = lo + b
                    i, ln = b // LANES, b % LANES
                    if status[0, g] != OK:
                        if record:
                            out_x[k, g] = np.nan
                            out_u[k, g] = np.nan
                        continue
                    p = Pc[b]
                    xt, y = _sample(L, i, ln, p, xs, noise[k, g])
                    if record:
                        out_x[k, g] = xt
                    rc = repeat(G[g], M[g], y, R[k, 0], R[k, 1], R[k, 2])
                    u = _invoke(step, C[g], S[g], y, rc, R[k, 1], R[k, 2])
                    u = supervise(Q[g], W[g], y, R[k, 0], u, watched_value(Q[g], S[g]))
                    if not math.isfinite(u):
                        status[0, g] = NONFINITE_CONTROL
                        status[1, g] = kg
                        if record:
                            out_u[k, g] = np.nan
                        _park(L, i, ln)
                        continue
                    _hold(L, i, ln, p, u, kg, buf, ua, g, dt, record, out_u, k, w0, acc, xt - R[k, 0], sat_tol)
            # the plant over [t_k, t_k+1): RK4 substeps, lanes innermost (vectorised)
            for i in range(n_blk):
                _rk4_lanes(L, i, h, substeps)
            for b in range(m):
                g = lo + b
                i, ln = b // LANES, b % LANES
                if status[0, g] != OK:
                    continue
                bad = False
                for j in range(nx):
                    if not math.isfinite(L[i, _RX + j, ln]):
                        bad = True
                if bad:
                    status[0, g] = NONFINITE_STATE
                elif abs(L[i, _RX + SX, ln]) > x_limit:
                    status[0, g] = DIVERGED
                else:
                    continue
                status[1, g] = kg
                _park(L, i, ln)
                if lanes_on:
                    _lanes_save(CB[i], ln, n_s, _lanes.SUP_NW, S, W, g)
        for b in range(m):
            for j in range(nx):
                X[j, lo + b] = L[b // LANES, _RX + j, b % LANES]
            if lanes_on and status[0, lo + b] == OK:
                _lanes_save(CB[b // LANES], b % LANES, n_s, _lanes.SUP_NW, S, W, lo + b)
    return 0


@nb.njit(cache=True, inline="always")
def _sample(L, i, ln, p, xs, nz):
    """(true displacement [m], measured output [m]) of lane ln of block i (xs: scratch state), sensor noise nz [m]"""
    for j in range(N_PLANT_X):
        xs[j] = L[i, _RX + j, ln]
    return x_true(xs), quantize(sensor_out(p, xs) + nz, p[P_ADC_LSB])


@nb.njit(cache=True, inline="always")
def _hold(L, i, ln, p, u, kg, buf, ua, g, dt, record, out_u, k, w0, acc, e, sat_tol):
    """the voltage u [V] of draw g (lane ln of block i) through the input chain onto its plant; its
    record and metrics (tracking error e [m])"""
    ua[g] = _input_chain(p, u, kg, buf[g], ua[g], dt)
    L[i, _RU, ln] = input_hysteresis(p, ua[g], buf[g])
    if record:
        out_u[k, g] = ua[g]
    if w0 >= 0 and kg >= w0:
        _accumulate(acc, g, e, ua[g], p[_UMIN], p[_UMAX], sat_tol)


@nb.njit(cache=True, inline="always")
def _park(L, i, b):
    """a failed lane: its plant at rest under 0 V, so that its (ignored) integration stays finite"""
    for j in range(N_PLANT_X + 1):
        L[i, _RX + j, b] = 0.0


@nb.njit(cache=True, inline="always")
def _accumulate(acc, g, e, u, u_min, u_max, sat_tol):
    """one sample of the streamed metrics of lane g (see ``A_N`` ..): tracking error e [m], held voltage u [V]"""
    n = acc[A_N, g]
    # Neumaier-compensated sum of e^2
    v = e * e
    s = acc[A_SE2, g]
    t = s + v
    if abs(s) >= abs(v):
        acc[A_CE2, g] += (s - t) + v
    else:
        acc[A_CE2, g] += (v - t) + s
    acc[A_SE2, g] = t
    ae = abs(e)
    if ae > acc[A_EMAX, g] or n == 0.0:
        acc[A_EMAX, g] = ae
    if u <= u_min + sat_tol or u >= u_max - sat_tol:
        acc[A_NSAT, g] += 1.0
    if n > 0.0:
        # Welford: mean and M2 of the increments u_k - u_{k-1}
        d = u - acc[A_UPREV, g]
        mean = acc[A_DMEAN, g]
        mean_new = mean + (d - mean) / n
        acc[A_DM2, g] += (d - mean) * (d - mean_new)
        acc[A_DMEAN, g] = mean_new
    acc[A_UPREV, g] = u
    acc[A_N, g] = n + 1.0


#: the loops for built-in kernels (``step`` = integer kind): compiled once, cached on disk
closed_loop = nb.njit(cache=True)(_closed_loop)
closed_loop_batch = nb.njit(cache=True, parallel=True, error_model="numpy")(_closed_loop_batch)
#: the same loops for user kernels passed as functions (not cacheable across processes)
closed_loop_custom = nb.njit(cache=False)(_closed_loop)
closed_loop_batch_custom = nb.njit(cache=False, parallel=True, error_model="numpy")(_closed_loop_batch)
