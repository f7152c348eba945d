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
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload

from ..controllers import _lanes
from ..controllers._dispatch import step_builtin
from ..controllers.repetitive import RC_PARAMS, repeat
from ..controllers.supervisor import supervise, watched_value
from ..models._kernels import (N_DELAY, N_INPUT_S, N_PLANT_P, N_PLANT_X, P_ADC_LSB, P_CA1, P_CA2, P_CC, P_CR1, P_CR2,
                               P_DAC_LSB, P_DELAY, P_KC, P_NPLAY, P_PLAY_R, P_PLAY_W, P_PLAY_W0, P_SENS_W, P_SLEW, SC1, SC2,
                               SQ, SX, SYS, input_hysteresis, plant_deriv_with, plant_products, plant_rhs, quantize,
                               rk4_axis, sensor_out)
from ..models.params import IDX
from ..models.twin import MAX_PLAY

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


@nb.njit(cache=True, inline="always")
def controller_period(step, p, s, q, w, g, m, y, r, r_dot, r_ddot, has_ff, u_ff):
    """one period of a controller in compiled code, as :meth:`KernelController.step` runs it: the repetitive
    stage (rows ``g``, ``m``) modifies the reference ``r`` [m], the controller's kernel (``step``: a built-in's
    integer kind or a compiled function; rows ``p``, ``s``) gives the voltage [V], ``u_ff`` [V] is added when
    ``has_ff``, and the supervisor (rows ``q``, ``w``) checks the unmodified reference; returns the voltage [V]
    (the one home of this sequence for the simulator's loops and the twin's lockstep)"""
    rc = repeat(g, m, y, r, r_dot, r_ddot)
    u = _invoke(step, p, s, y, rc, r_dot, r_ddot)
    if has_ff:
        u += u_ff  # a voltage feedforward added to the controller's output
    return supervise(q, w, y, r, u, watched_value(q, s))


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
    has_ff = R.shape[2] > 3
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
            u = controller_period(step, C[i], S[i], Q[i], W[i], G[i], M[i], y, R[k, i, 0], R[k, i, 1], R[k, i, 2],
                                  has_ff, R[k, i, 3] if has_ff else 0.0)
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


#: lanes of one vector block of the batched loop (``controllers._lane_gen``: the stride of its rows)
LANES = _lanes.LANES
#: a block runs its first ``used_lanes(n)`` lanes, n its draws rounded up to a multiple of LANE_STEP (two
#: AVX2 vectors): a block of few draws costs what an 8-lane block did, a full one 16 lanes' worth of
#: overlapped work (benchmarks/bench_batch.py)
LANE_STEP = 8


@nb.njit(cache=True, inline="always")
def used_lanes(n):
    """the lanes a block of n draws runs: n rounded up to a multiple of LANE_STEP, at most LANES"""
    return min(LANES, (n + LANE_STEP - 1) // LANE_STEP * LANE_STEP)

_RC_ON = RC_PARAMS["ON"]

#: per-draw metric accumulators of the batched loop (rows of ``acc``), over the samples k >= w0:
#: number of samples, max |e|, samples at a voltage limit, the previous held voltage, Welford mean and
#: M2 of the voltage increments; the sum of e^2 in numpy's pairwise order (``pairwise_plan``): the
#: eight accumulators of a leaf (``A_PW`` ..), its result, then (rows N_ACC ..) the stack of partial sums,
#: whose first row ends as the sum
A_N, A_EMAX, A_NSAT, A_UPREV, A_DMEAN, A_DM2, A_RES = range(7)
A_PW = 7
N_ACC = A_PW + 8
#: numpy's pairwise summation (``@TYPE@_pairwise_sum``, numpy/_core/src/umath/loops_utils.h.src): a run
#: of at most PW_BLOCK values is a leaf, summed with 8 accumulators; a longer one is split in two
PW_BLOCK = 128

#: rows of a vector block of the batched loop, ``B[row * LANES + lane]`` (every row at a constant offset:
#: LLVM then sees the lane loops' accesses apart and vectorises them without runtime checks): the packed
#: plant column, the plant state, the voltage the plant sees, the first three RK4 stage derivatives (the
#: fourth goes straight into the step); the input chain: held DAC voltage, its state (delay line, play
#: outputs), the delay [samples] and this period's slot, the play count; the period's values: sensor
#: noise, true and measured displacement, the supervised controller output (then saturated and
#: quantised), the voltage out of the delay line, the plays' weighted sum; the lane's run flag (1.0 while
#: its draw runs; 0.0 failed or padding), the status it fails with in this period (0: none), the metric
#: accumulators (``A_N`` ..), the plant's coefficient products (``plant_products``)
_RX = N_PLANT_P
_RU = _RX + N_PLANT_X
_RK = _RU + 1
_RUA = _RK + 3 * N_PLANT_X
_RBUF = _RUA + 1
_RD = _RBUF + N_INPUT_S
_RJ = _RD + 1
_RNP = _RJ + 1
_RNZ = _RNP + 1
_RXT = _RNZ + 1
_RY = _RXT + 1
_RUC = _RY + 1
_RUN = _RUC + 1
_RHY = _RUN + 1
_RLIVE = _RHY + 1
_RBAD = _RLIVE + 1
_RACC = _RBAD + 1
_RPP = _RACC + N_ACC
#: the fixed rows; a block of a metrics run has the pairwise stack's rows after them
N_BLOCK_ROWS = _RPP + 4


def pairwise_plan(w0, n):
    """the leaves of numpy's pairwise sum of the n samples from global step w0 on, in order, as rows
    (first step, length, stack row, folds): a leaf's sum goes to its stack row, then ``folds`` times
    the row above takes the sum of itself and the row below (left + right, as numpy adds the halves).
    ``np.sum`` of the n values (and so ``np.mean``, the sum over n) is then the first stack row, bit for
    bit. E.g. ``pairwise_plan(0, 300)``: [[0, 72, 0, 0], [72, 72, 1, 1], [144, 72, 1, 0], [216, 84, 2, 2]]
    (int64, (n_leaves, 4)): 300 = 144 + 156, 144 = 72 + 72, 156 = 72 + 84."""
    leaves = []

    def walk(first, m, row):
        if m <= PW_BLOCK:
            leaves.append([first, m, row, 0])
            return
        half = m // 2
        half -= half % 8
        walk(first, half, row)
        walk(first + half, m - half, row + 1)
        leaves[-1][3] += 1

    # the recursion is log2(n / PW_BLOCK) deep: no stack limit in sight
    walk(w0, n, 0)
    return np.array(leaves, dtype=np.int64).reshape(-1, 4)


def n_stack_rows(plan):
    """the stack rows a pairwise plan uses"""
    return int(plan[:, 2].max()) + 1 if plan.shape[0] else 0


def _prefetcher(write):
    @intrinsic
    def prefetch(typingctx, arr, i, j):
        """a hint to the CPU: bring the cache line of the 2-d array element arr[i, j] in (``llvm.prefetch``:
        no load, never faults, no effect on the values)"""
        sig = types.void(arr, i, j)

        def codegen(context, builder, signature, args):
            aryty = signature.args[0]
            ary = context.make_array(aryty)(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1], args[2]], wraparound=False,
                                           boundscheck=False)
            i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                                "llvm.prefetch.p0")
            builder.call(fn, [builder.bitcast(ptr, i8p), i32(int(write)), i32(3), i32(1)])
            return context.get_dummy_value()

        return sig, codegen

    return prefetch


#: prefetch hints for reading and for writing (``_prefetcher``)
_prefetch_read = _prefetcher(False)
_prefetch_write = _prefetcher(True)


@nb.njit(cache=True, inline="always")
def _prefetch_row(A, k, g0, nv, write):
    """the cache lines of A[k, g0 : g0 + nv] (nv <= LANES: at most 3 lines of 64 bytes) asked for in advance"""
    for b in range(0, nv, 8):
        if write:
            _prefetch_write(A, k, g0 + b)
        else:
            _prefetch_read(A, k, g0 + b)
    if write:
        _prefetch_write(A, k, g0 + nv - 1)
    else:
        _prefetch_read(A, k, g0 + nv - 1)


@nb.njit(cache=True, inline="always")
def _fill(F, o, n, v):
    """F[o : o + n] = v (o: a uint64 offset; a loop of its own, vectorised)"""
    for b in range(n):
        F[o + b] = v


@nb.njit(cache=True, inline="always")
def _copy(D, od, S, os, n):
    """D[od : od + n] = S[os : os + n] (uint64 offsets; a loop of its own, vectorised)"""
    for b in range(n):
        D[od + b] = S[os + b]


@nb.njit(cache=True, inline="always")
def _o(row):
    """the flat offset of block row ``row`` (a uint64 constant: signed indices add wraparound branches)"""
    return nb.uint64(row * LANES)


# ``_column(B, u)``: the packed plant column of lane u of block B as a tuple (register values, no array
# view: a view inside the lane loop costs reference counting calls that stop the vectoriser); generated
# for N_PLANT_P entries
_ns: dict = {"uint64": nb.uint64}
exec("def _column(B, u):\n    return (" + ", ".join(f"B[u + uint64({j * LANES})]" for j in range(N_PLANT_P)) + ",)\n", _ns)
_column = nb.njit(inline="always")(_ns.pop("_column"))  # inlined into the cached loop


@nb.njit(cache=True, inline="always")
def _store(B, u, dst, a):
    """the tuple a (N_PLANT_X values) into rows dst.. of lane u"""
    for j in range(N_PLANT_X):
        B[u + dst + nb.uint64(j * LANES)] = a[j]


@nb.njit(cache=True, inline="always")
def _stage(B, u, co, src, creep, contact):
    """the plant derivative of lane u at its state + co * (the derivative in rows src..); src < 0: at its state
    (``plant_deriv_with``, the row's coefficient products from the block's rows ``_RPP``..)"""
    x0 = _o(_RX)
    pp = _o(_RPP)
    b1s1, k2w2w2, z2w2, w2w2 = B[u + pp], B[u + pp + _o(1)], B[u + pp + _o(2)], B[u + pp + _o(3)]
    if src < 0:
        return plant_deriv_with(_column(B, u), b1s1, k2w2w2, z2w2, w2w2, B[u + x0], B[u + x0 + _o(1)],
                                B[u + x0 + _o(2)], B[u + x0 + _o(3)], B[u + x0 + _o(4)], B[u + x0 + _o(5)],
                                B[u + x0 + _o(6)], B[u + x0 + _o(7)], B[u + x0 + _o(8)], B[u + _o(_RU)], 0.0, creep,
                                contact)
    s = nb.uint64(src)
    return plant_deriv_with(_column(B, u), b1s1, k2w2w2, z2w2, w2w2, B[u + x0] + co * B[u + s],
                            B[u + x0 + _o(1)] + co * B[u + s + _o(1)], B[u + x0 + _o(2)] + co * B[u + s + _o(2)],
                            B[u + x0 + _o(3)] + co * B[u + s + _o(3)], B[u + x0 + _o(4)] + co * B[u + s + _o(4)],
                            B[u + x0 + _o(5)] + co * B[u + s + _o(5)], B[u + x0 + _o(6)] + co * B[u + s + _o(6)],
                            B[u + x0 + _o(7)] + co * B[u + s + _o(7)], B[u + x0 + _o(8)] + co * B[u + s + _o(8)],
                            B[u + _o(_RU)], 0.0, creep, contact)


@nb.njit(cache=True, inline="always")
def _advance(B, u, j, d4, h6):
    """state j of lane u advanced by one RK4 step: + h6 (k1 + 2 k2 + 2 k3 + k4), k1..k3 from their rows, k4 = d4"""
    o = nb.uint64(j * LANES)
    B[u + _o(_RX) + o] = B[u + _o(_RX) + o] + h6 * (B[u + _o(_RK) + o] + 2.0 * B[u + _o(_RK + N_PLANT_X) + o]
                                                    + 2.0 * B[u + _o(_RK + 2 * N_PLANT_X) + o] + d4)


@nb.njit(cache=True, inline="always")
def _rk4_items(B, n, h, substeps, creep, contact):
    """``_rk4_block`` with the creep / contact terms of the plant (``plant_deriv_items``) or without"""
    hh = 0.5 * h
    h6 = h / 6.0
    k1, k2, k3 = _RK * LANES, (_RK + N_PLANT_X) * LANES, (_RK + 2 * N_PLANT_X) * LANES
    for _ in range(substeps):
        for b in range(n):
            u = nb.uint64(b)
            _store(B, u, nb.uint64(k1), _stage(B, u, 0.0, -1, creep, contact))
        for b in range(n):
            u = nb.uint64(b)
            _store(B, u, nb.uint64(k2), _stage(B, u, hh, k1, creep, contact))
        for b in range(n):
            u = nb.uint64(b)
            _store(B, u, nb.uint64(k3), _stage(B, u, hh, k2, creep, contact))
        # the last stage and the step in one lane loop (its derivative straight into the sum, not stored)
        for b in range(n):
            u = nb.uint64(b)
            d0, d1, d2, d3, d4, d5, d6, d7, d8 = _stage(B, u, h, k3, creep, contact)
            _advance(B, u, 0, d0, h6)
            _advance(B, u, 1, d1, h6)
            _advance(B, u, 2, d2, h6)
            _advance(B, u, 3, d3, h6)
            _advance(B, u, 4, d4, h6)
            _advance(B, u, 5, d5, h6)
            _advance(B, u, 6, d6, h6)
            _advance(B, u, 7, d7, h6)
            _advance(B, u, 8, d8, h6)


#: the plant items a block's RK4 computes (``_rk4_block``): bits, set when some lane of the block has the item on
RK_CREEP, RK_CONTACT = 1, 2


@nb.njit(cache=True, error_model="numpy")
def _rk4_block(B, n, h, substeps, items):
    """``substeps`` RK4 steps of length h [s] of the first n plants of block B: stage by stage, the
    lanes innermost (short independent bodies, vectorised and overlapped), branch-free; the arithmetic
    of ``models._kernels.rk4_axis`` (bitwise the same), without the terms of the items (``RK_CREEP``,
    ``RK_CONTACT``) switched off in every lane of the block (``plant_deriv_items``: exact zeros)"""
    if items == RK_CREEP | RK_CONTACT:
        _rk4_items(B, n, h, substeps, True, True)
    elif items == RK_CREEP:
        _rk4_items(B, n, h, substeps, True, False)
    elif items == RK_CONTACT:
        _rk4_items(B, n, h, substeps, False, True)
    else:
        _rk4_items(B, n, h, substeps, False, False)


@nb.njit(cache=True, inline="always")
def _block_items(B):
    """the plant items (``RK_CREEP`` ..) some lane of block B has on (non-zero coefficients in its column)"""
    items = 0
    for b in range(LANES):
        if B[P_CA1 * LANES + b] != 0.0 or B[P_CA2 * LANES + b] != 0.0 or B[P_CR1 * LANES + b] != 0.0 \
                or B[P_CR2 * LANES + b] != 0.0:
            items |= RK_CREEP
        if B[P_KC * LANES + b] != 0.0 or B[P_CC * LANES + b] != 0.0:
            items |= RK_CONTACT
    return items


@nb.njit(cache=True, error_model="numpy")
def _sample_block(B, n):
    """the true displacement and the measured output [m] of the n lanes of block B (``x_true``, ``sensor_out``
    and the ADC's ``quantize`` as selects: the same operations)"""
    x0 = _o(_RX)
    for b in range(n):
        u = nb.uint64(b)
        xt = B[u + x0 + _o(SX)] + B[u + x0 + _o(SQ)] + B[u + x0 + _o(SC1)] + B[u + x0 + _o(SC2)]
        v = (B[u + x0 + _o(SYS)] if B[u + _o(P_SENS_W)] > 0.0 else xt) + B[u + _o(_RNZ)]
        lsb = B[u + _o(P_ADC_LSB)]
        B[u + _o(_RXT)] = xt
        B[u + _o(_RY)] = np.floor(v / lsb + 0.5) * lsb if lsb > 0.0 else v


@nb.njit(cache=True, error_model="numpy")
def _hold_block(B, n, dt, n_delay, n_play):
    """the supervised controller outputs [V] of the n lanes of block B through their input chains onto the
    plants (``_input_chain`` and ``input_hysteresis`` as selects, the same operations; n_delay, n_play: the
    block's largest delay and play count). A running lane whose output is not finite gets the status
    NONFINITE_CONTROL in its failure row (its chain then holds meaningless values); returns whether one did."""
    bad = False
    for b in range(n):
        u = nb.uint64(b)
        v = B[u + _o(_RUC)]
        fail = (B[u + _o(_RLIVE)] != 0.0) & (not math.isfinite(v))
        B[u + _o(_RBAD)] = float(NONFINITE_CONTROL) if fail else 0.0
        bad |= fail
        lo, hi = B[u + _o(_UMIN)], B[u + _o(_UMAX)]
        v = lo if v < lo else (hi if v > hi else v)
        lsb = B[u + _o(P_DAC_LSB)]
        v = np.floor(v / lsb + 0.5) * lsb if lsb > 0.0 else v
        B[u + _o(_RUC)] = v
        B[u + _o(_RUN)] = v
    # the delay line: the lanes with a delay take the voltage of their slot this period and store the new one
    for s in range(n_delay):
        os = _o(_RBUF) + nb.uint64(s * LANES)
        fs = float(s)
        for b in range(n):
            u = nb.uint64(b)
            hit = (B[u + _o(_RJ)] == fs) & (B[u + _o(_RD)] > fs)
            old = B[u + os]
            B[u + os] = B[u + _o(_RUC)] if hit else old
            B[u + _o(_RUN)] = old if hit else B[u + _o(_RUN)]
    for b in range(n):
        u = nb.uint64(b)
        j = B[u + _o(_RJ)] + 1.0
        B[u + _o(_RJ)] = 0.0 if j >= B[u + _o(_RD)] else j
        # the slew limit about the voltage held in the previous period
        v = B[u + _o(_RUN)]
        slew = B[u + _o(P_SLEW)]
        hold = B[u + _o(_RUA)]
        lim = slew * dt
        s = hold + lim if v > hold + lim else (hold - lim if v < hold - lim else v)
        v = s if slew > 0.0 else v
        B[u + _o(_RUA)] = v
        B[u + _o(_RHY)] = B[u + _o(P_PLAY_W0)] * v
    # the input plays (the lanes past their count keep their outputs)
    for i in range(n_play):
        orr = _o(P_PLAY_R) + nb.uint64(i * LANES)
        ow = _o(P_PLAY_W) + nb.uint64(i * LANES)
        oy = _o(_RBUF + N_DELAY) + nb.uint64(i * LANES)
        fi = float(i)
        for b in range(n):
            u = nb.uint64(b)
            v = B[u + _o(_RUA)]
            r = B[u + orr]
            y = B[u + oy]
            y2 = v - r if v - r > y else (v + r if v + r < y else y)
            on = fi < B[u + _o(_RNP)]
            B[u + oy] = y2 if on else y
            B[u + _o(_RHY)] = B[u + _o(_RHY)] + B[u + ow] * y2 if on else B[u + _o(_RHY)]
    for b in range(n):
        u = nb.uint64(b)
        ue = B[u + _o(_RUA)] if B[u + _o(_RNP)] == 0.0 else B[u + _o(_RHY)]
        B[u + _o(_RU)] = ue if B[u + _o(_RLIVE)] != 0.0 else 0.0
    return bad


@nb.njit(cache=True, error_model="numpy")
def _accumulate_block(B, n, r, sat_tol, slot, add):
    """one sample of the streamed metrics (``A_N`` ..) of the running lanes of block B: tracking error
    (true displacement - r [m]), held voltage [V]; e^2 into the pairwise row ``slot`` (``add``: onto it,
    else it starts there); the branches of a max and of Welford's update as selects (the same operations)"""
    a = _o(_RACC)
    o_s = _o(_RACC + slot)
    for b in range(n):
        u = nb.uint64(b)
        live = B[u + _o(_RLIVE)] != 0.0
        e = B[u + _o(_RXT)] - r
        uh = B[u + _o(_RUA)]
        cnt = B[u + a + _o(A_N)]
        # e^2 in numpy's pairwise order (a leaf's first value in a row: numpy assigns it, or adds it to 0.0,
        # which gives the same e^2 >= 0)
        v = e * e
        s = B[u + o_s]
        B[u + o_s] = (s + v if add else v) if live else s
        ae = abs(e)
        B[u + a + _o(A_EMAX)] = ae if live & ((ae > B[u + a + _o(A_EMAX)]) | (cnt == 0.0)) else B[u + a + _o(A_EMAX)]
        sat = (uh <= B[u + _o(_UMIN)] + sat_tol) | (uh >= B[u + _o(_UMAX)] - sat_tol)
        B[u + a + _o(A_NSAT)] = B[u + a + _o(A_NSAT)] + 1.0 if live & sat else B[u + a + _o(A_NSAT)]
        # Welford: mean and M2 of the increments u_k - u_{k-1}
        d = uh - B[u + a + _o(A_UPREV)]
        mean = B[u + a + _o(A_DMEAN)]
        mean_new = mean + (d - mean) / cnt
        w = live & (cnt > 0.0)
        B[u + a + _o(A_DM2)] = B[u + a + _o(A_DM2)] + (d - mean) * (d - mean_new) if w else B[u + a + _o(A_DM2)]
        B[u + a + _o(A_DMEAN)] = mean_new if w else mean
        B[u + a + _o(A_UPREV)] = uh if live else B[u + a + _o(A_UPREV)]
        B[u + a + _o(A_N)] = cnt + 1.0 if live else cnt


@nb.njit(cache=True, error_model="numpy")
def _fold8_block(B, n):
    """the end of a leaf's 8-way part: its accumulators added as numpy adds them, into ``A_RES``"""
    a = _o(_RACC + A_PW)
    for b in range(n):
        u = nb.uint64(b)
        r = (((B[u + a] + B[u + a + _o(1)]) + (B[u + a + _o(2)] + B[u + a + _o(3)]))
             + ((B[u + a + _o(4)] + B[u + a + _o(5)]) + (B[u + a + _o(6)] + B[u + a + _o(7)])))
        B[u + _o(_RACC + A_RES)] = r if B[u + _o(_RLIVE)] != 0.0 else B[u + _o(_RACC + A_RES)]


@nb.njit(cache=True, error_model="numpy")
def _push_block(B, n, row, folds):
    """the end of a leaf: its sum onto the stack (block row N_BLOCK_ROWS + ``row``), then ``folds`` halves
    added (the row above += this one)"""
    for b in range(n):
        u = nb.uint64(b)
        if B[u + _o(_RLIVE)] != 0.0:
            B[u + _o(N_BLOCK_ROWS + row)] = B[u + _o(_RACC + A_RES)]
    for j in range(folds):
        top = _o(N_BLOCK_ROWS + row - j)
        below = _o(N_BLOCK_ROWS + row - j - 1)
        for b in range(n):
            u = nb.uint64(b)
            if B[u + _o(_RLIVE)] != 0.0:
                B[u + below] = B[u + below] + B[u + top]


@nb.njit(cache=True, error_model="numpy")
def _check_block(B, n, x_limit):
    """the running lanes of block B whose plant state is not finite (NONFINITE_STATE) or beyond x_limit [m]
    (DIVERGED) get that status in their failure row; returns whether one did"""
    bad = False
    x0 = _o(_RX)
    for b in range(n):
        u = nb.uint64(b)
        fin = True
        for j in range(N_PLANT_X):
            fin = fin & math.isfinite(B[u + x0 + nb.uint64(j * LANES)])
        code = float(NONFINITE_STATE) if not fin else (float(DIVERGED) if abs(B[u + x0 + _o(SX)]) > x_limit else 0.0)
        code = code if B[u + _o(_RLIVE)] != 0.0 else 0.0
        B[u + _o(_RBAD)] = code
        bad |= code != 0.0
    return bad


@nb.njit(cache=True, inline="always")
def _park(B, b):
    """a failed lane: its plant at rest under 0 V, so that its (ignored) integration stays finite; not running"""
    for j in range(N_PLANT_X + 1):
        B[(_RX + j) * LANES + b] = 0.0
    B[_RLIVE * LANES + b] = 0.0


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


@nb.njit(cache=True, inline="always")
def _fail(B, F, lanes_on, n_s, S, W, g0, nv, status, kg):
    """the lanes of block B (draws g0..g0+nv) with a status in their failure row: the status and step kg
    recorded, the lane parked, its controller and supervisor states (lane forms: in F) saved"""
    for b in range(nv):
        code = B[_RBAD * LANES + b]
        if code != 0.0:
            status[0, g0 + b] = int(code)
            status[1, g0 + b] = kg
            _park(B, b)
            if lanes_on:
                _lanes_save(F, b, n_s, _lanes.SUP_NW, S, W, g0 + b)


def _closed_loop_batch(step, C, S, Q, W, G, M, P, R, noise, ua, buf, X, k0, dt, substeps, x_limit, chunk,
                       out_x, out_u, status, w0, sat_tol, acc, plan):
    """Batched single-axis loop over n_b plants (no cross-coupling), shared reference: time-major,
    structure of arrays, the draws innermost.

    P (n_p, n_b) packed plant columns; X (N_PLANT_X, n_b) plant state, ua (n_b,) held DAC voltage
    and buf (n_b, N_INPUT_S) input chain state, all carried in place across calls (a run may be
    split in time blocks; k0 is the global index of the block's first step); controllers C, S and
    supervisors Q, W and repetitive stages G, M (in place) are (n_b, .) rows. R (n_steps, 3) reference,
    noise (n_steps, n_b) [m], or (0, n_b): no noise.
    ``status`` (2, n_b), in place: (code, step) per plant; a plant whose code is not OK is not
    simulated any more (its state is then meaningless). Outputs: out_x / out_u (n_steps, n_b) true
    displacement and held voltage (NaN once failed), or 0 rows to record nothing; ``acc``
    (N_ACC + stack rows, n_b), in place: the metrics over the global steps k >= w0 (w0 < 0: none), the sum
    of e^2 by the leaves of ``plan`` (``pairwise_plan(w0, n)``, n the samples from w0 to the run's end).

    Threads take chunks of ``chunk`` plants (the caller sets numba's schedule), held in vector blocks of
    LANES lanes (``_RX`` ..: a structure of arrays), each of which runs its first ``used_lanes`` lanes
    (its draws rounded up to LANE_STEP). Per control period and block: the sampling (``_sample_block``), the
    controller and the supervisor in their lane forms (``controllers._lanes``, generated from the
    scalar kernels' source) or, for a kernel without one, a user kernel or an active repetitive stage,
    lane by lane (scalar kernels); the input chain and the metrics (``_hold_block``,
    ``_accumulate_block``), the RK4 substeps (``_rk4_block``) and the failure check (``_check_block``):
    every one a loop across the lanes, branch-free (selects), so that LLVM vectorises it; a lane that
    fails is parked and its values are never read back. Every operation is the scalar path's, in the same
    order: the results are bitwise those of :func:`closed_loop` (no fastmath; division by zero gives inf
    instead of raising).
    """
    n_steps = R.shape[0]
    n_p, n_b = P.shape
    nx = N_PLANT_X
    h = dt / substeps
    record = out_x.shape[0] > 0
    n_chunks = (n_b + chunk - 1) // chunk
    n_stk = acc.shape[0] - N_ACC
    n_leaves = plan.shape[0]
    rows = _lane_rows(step)
    lanes_on = _use_lanes(rows, C, S, Q, W, G)
    n_s, c_live, c_ret, c_y, c_r, c_rd, c_rdd, c_p = rows
    has_noise = noise.shape[0] > 0
    # the flat offsets of the lane forms' input and result rows (uint64: no wraparound code in the lane loops)
    o_y, o_live, o_ret = _o(max(c_y, 0)), _o(max(c_live, 0)), _o(max(c_ret, 0))
    o_r, o_rd, o_rdd = _o(max(c_r, 0)), _o(max(c_rd, 0)), _o(max(c_rdd, 0))
    o_sy, o_sr, o_su = _o(_lanes.SUP_Y), _o(_lanes.SUP_R), _o(_lanes.SUP_U)
    o_slive, o_sret, o_sw = _o(_lanes.SUP_LIVE), _o(_lanes.SUP_RET), _o(_lanes.SUP_WATCHED)
    o_wlive, o_wret = _o(_lanes.WATCH_LIVE), _o(_lanes.WATCH_RET)
    for c in nb.prange(n_chunks):
        lo = c * chunk
        m = min(n_b, lo + chunk) - lo
        n_blk = (m + LANES - 1) // LANES
        # the chunk's lanes in vector blocks (padding lanes: copies of the chunk's first plant, not running)
        L = np.zeros((n_blk, (N_BLOCK_ROWS + n_stk) * LANES))
        n_delay = np.zeros(n_blk, dtype=np.int64)
        n_play = np.zeros(n_blk, dtype=np.int64)
        items = np.zeros(n_blk, dtype=np.int64)
        for i in range(n_blk):
            B = L[i]
            for b in range(LANES):
                g = lo + i * LANES + b if i * LANES + b < m else lo
                for j in range(n_p):
                    B[j * LANES + b] = P[j, g]
                for j in range(nx):
                    B[(_RX + j) * LANES + b] = X[j, g]
                B[_RUA * LANES + b] = ua[g]
                for j in range(N_INPUT_S):
                    B[(_RBUF + j) * LANES + b] = buf[g, j]
                d = int(P[P_DELAY, g])
                B[_RD * LANES + b] = d
                B[_RJ * LANES + b] = k0 % d if d > 0 else 0
                n_delay[i] = max(n_delay[i], min(d, N_INPUT_S))
                npl = int(P[P_NPLAY, g])
                B[_RNP * LANES + b] = npl
                n_play[i] = max(n_play[i], min(npl, MAX_PLAY))
                for j in range(N_ACC):
                    B[(_RACC + j) * LANES + b] = acc[j, g]
                for j in range(n_stk):
                    B[(N_BLOCK_ROWS + j) * LANES + b] = acc[N_ACC + j, g]
                B[_RLIVE * LANES + b] = 1.0
                pp = plant_products(P[:, g])
                for j in range(4):
                    B[(_RPP + j) * LANES + b] = pp[j]
                if i * LANES + b >= m or status[0, g] != OK:
                    _park(B, b)
            items[i] = _block_items(B)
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
        leaf = 0
        for k in range(n_steps):
            kg = k0 + k
            # the metrics' pairwise sum: this sample's row in its leaf (the same for every lane)
            on = w0 >= 0 and kg >= w0 and n_leaves > 0
            slot, add, fold8, end = A_RES, False, False, False
            if on:
                while leaf + 1 < n_leaves and plan[leaf + 1, 0] <= kg:
                    leaf += 1
                q = kg - plan[leaf, 0]
                n_l = plan[leaf, 1]
                n_8 = n_l - n_l % 8
                if n_l < 8:
                    add = q > 0
                elif q < 8:
                    slot = A_PW + q
                elif q < n_8:
                    slot, add = A_PW + q % 8, True
                else:
                    add = True
                fold8 = n_l >= 8 and q == n_8 - 1
                end = q == n_l - 1
            for i in range(n_blk):
                B = L[i]
                F = CB[i]
                g0 = lo + i * LANES
                nv = min(LANES, m - i * LANES)
                nu = used_lanes(nv)
                # sample (the noise rows stay 0.0 without noise); the next period's noise and record lines asked
                # for now (the arrays are (n_steps, n_b): a block reads 1-3 lines of a new row each period)
                if k + 1 < n_steps:
                    if has_noise:
                        _prefetch_row(noise, k + 1, g0, nv, False)
                    if record:
                        _prefetch_row(out_x, k + 1, g0, nv, True)
                        _prefetch_row(out_u, k + 1, g0, nv, True)
                if has_noise:
                    for b in range(nv):
                        B[_RNZ * LANES + b] = noise[k, g0 + b]
                _sample_block(B, nu)
                if record:
                    for b in range(nv):
                        out_x[k, g0 + b] = B[_RXT * LANES + b] if B[_RLIVE * LANES + b] != 0.0 else np.nan
                # control and supervise: the lane forms (vectorised; every lane runs them, the lanes without a
                # running draw on values never read back), or lane by lane (scalar kernels)
                if lanes_on:
                    # the inputs, row by row (loops of their own: vectorised, whatever the kernel's rows)
                    _copy(F, o_sy, B, _o(_RY), nu)
                    _copy(F, o_y, F, o_sy, nu)
                    _fill(F, o_live, nu, 1.0)
                    _fill(F, o_wlive, nu, 1.0)
                    _fill(F, o_slive, nu, 1.0)
                    _fill(F, o_r, nu, R[k, 0])
                    _fill(F, o_rd, nu, R[k, 1])
                    _fill(F, o_rdd, nu, R[k, 2])
                    _fill(F, o_sr, nu, R[k, 0])
                    _step_lanes(step, F, nu)
                    _lanes.watched_lanes(F, nu)
                    _copy(F, o_su, F, o_ret, nu)
                    _copy(F, o_sw, F, o_wret, nu)
                    _lanes.supervise_lanes(F, nu)
                    _copy(B, _o(_RUC), F, o_sret, nu)
                else:
                    for b in range(nv):
                        if B[_RLIVE * LANES + b] != 0.0:
                            g = g0 + b
                            y = B[_RY * LANES + b]
                            B[_RUC * LANES + b] = controller_period(step, C[g], S[g], Q[g], W[g], G[g], M[g], y, R[k, 0],
                                                                    R[k, 1], R[k, 2], False, 0.0)
                # hold: the input chain onto the plant; the record and the metrics
                if _hold_block(B, nu, dt, n_delay[i], n_play[i]):
                    _fail(B, F, lanes_on, n_s, S, W, g0, nv, status, kg)
                if record:
                    for b in range(nv):
                        out_u[k, g0 + b] = B[_RUA * LANES + b] if B[_RLIVE * LANES + b] != 0.0 else np.nan
                if on:
                    _accumulate_block(B, nu, R[k, 0], sat_tol, slot, add)
                    if fold8:
                        _fold8_block(B, nu)
                    if end:
                        _push_block(B, nu, plan[leaf, 2], plan[leaf, 3])
                # the plant over [t_k, t_k+1): RK4 substeps, lanes innermost (vectorised)
                _rk4_block(B, nu, h, substeps, items[i])
                if _check_block(B, nu, x_limit):
                    _fail(B, F, lanes_on, n_s, S, W, g0, nv, status, kg)
        for b in range(m):
            B = L[b // LANES]
            ln = b % LANES
            g = lo + b
            for j in range(nx):
                X[j, g] = B[(_RX + j) * LANES + ln]
            ua[g] = B[_RUA * LANES + ln]
            for j in range(N_INPUT_S):
                buf[g, j] = B[(_RBUF + j) * LANES + ln]
            for j in range(N_ACC):
                acc[j, g] = B[(_RACC + j) * LANES + ln]
            for j in range(n_stk):
                acc[N_ACC + j, g] = B[(N_BLOCK_ROWS + j) * LANES + ln]
            if lanes_on and status[0, g] == OK:
                _lanes_save(CB[b // LANES], ln, n_s, _lanes.SUP_NW, S, W, g)
    return 0


#: the loops for built-in kernels (``step`` = integer kind): compiled once, cached on disk
closed_loop = nb.njit(cache=True)(_closed_loop)
closed_loop_batch = nb.njit(cache=True, parallel=True, error_model="numpy")(_closed_loop_batch)
#: the same loops for user kernels passed as functions (not cacheable across processes)
closed_loop_custom = nb.njit(cache=False)(_closed_loop)
closed_loop_batch_custom = nb.njit(cache=False, parallel=True, error_model="numpy")(_closed_loop_batch)
