"""Compiled plant kernels: Eq. (6) plus the realism items of METHOD §6.5, one axis per row.

Packed plant row (float64, length N_PLANT_P): the 13 stage coefficients of ``params.IDX`` followed by
the realism block below. Plant state (length N_PLANT_X): x, v, z, q, qd, ua, ys, c1, c2.

Beyond METHOD: a payload (its mass is added to the row's ``m``), a unilateral elastic contact (an
object at x_c pushes back with k_c (x - x_c) + c_c x' while the sensor point is beyond x_c, and
never pulls) and input-side Prandtl-Ishlinskii hysteresis (play operators on the held DAC
voltage, :func:`input_hysteresis`; rate-independent, so exact once per sample under the
zero-order hold). The input chain of one axis keeps its state in one row of length
N_INPUT_S (:func:`input_state`): the delay line, then the play operators' outputs.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .params import IDX, N_STAGE_P, StageParams, stage_values
from .twin import MAX_PLAY, Realism

# realism block of the plant row
P_AMP_W = N_STAGE_P + 0      # amplifier corner [rad/s], 0 = off
P_SENS_W = N_STAGE_P + 1     # sensor corner [rad/s], 0 = off
P_W2 = N_STAGE_P + 2         # second mode [rad/s] (0 when the mode is off)
P_ZETA2 = N_STAGE_P + 3      # (0 when the mode is off)
P_KAPPA2 = N_STAGE_P + 4     # 0 = off
P_CA1 = N_STAGE_P + 5        # creep amplitudes (relative to F/k)
P_CA2 = N_STAGE_P + 6
P_CR1 = N_STAGE_P + 7        # creep rates 1/tau [1/s] (0 when creep is off)
P_CR2 = N_STAGE_P + 8
P_DAC_LSB = N_STAGE_P + 9    # [V], 0 = off
P_ADC_LSB = N_STAGE_P + 10   # [m], 0 = off
P_SLEW = N_STAGE_P + 11      # [V/s], 0 = off
P_DELAY = N_STAGE_P + 12     # samples
P_NOISE = N_STAGE_P + 13     # sensor noise RMS [m] (noise itself is passed as an array)
P_KC = N_STAGE_P + 14        # contact stiffness [N/m], 0 = off
P_CC = N_STAGE_P + 15        # contact damping [N*s/m]
P_XC = N_STAGE_P + 16        # contact position [m]
P_NPLAY = N_STAGE_P + 17     # number of input play operators, 0 = off
P_PLAY_W0 = N_STAGE_P + 18   # weight of the input itself
P_PLAY_R = N_STAGE_P + 19    # MAX_PLAY radii [V]
P_PLAY_W = P_PLAY_R + MAX_PLAY  # MAX_PLAY weights [-]
N_PLANT_P = P_PLAY_W + MAX_PLAY

#: input chain state of one axis: the delay line (8 slots), then the play operators' outputs [V]
N_DELAY = 8
N_INPUT_S = N_DELAY + MAX_PLAY

SX, SV, SZ, SQ, SQD, SUA, SYS, SC1, SC2 = range(9)
N_PLANT_X = 9
STATE_NAMES = ("x", "v", "z", "q", "qd", "ua", "ys", "c1", "c2")

_m, _c, _k, _gu = IDX["m"], IDX["c"], IDX["k"], IDX["g_u"]
_p1, _p3, _p5 = IDX["psi1"], IDX["psi3"], IDX["psi5"]
_s0, _s1, _b0, _b1 = IDX["sigma0"], IDX["sigma1"], IDX["beta0"], IDX["beta1"]


def pack_plant(p: StageParams, realism: Realism) -> np.ndarray:
    """one packed plant row for the true parameters ``p`` and the realism items ``realism``"""
    return pack_plants([p], realism)[0]


def pack_plants(plants, realism: Realism) -> np.ndarray:
    """the packed plant rows (len(plants), N_PLANT_P) of the true parameters ``plants`` (a sequence of
    StageParams) under one set of realism items ``realism``"""
    rows = np.zeros((len(plants), N_PLANT_P))
    rows[:, :N_STAGE_P] = [stage_values(p) for p in plants]
    rows[:, _m] += realism.payload_mass
    rows[:, P_AMP_W] = 2 * np.pi * realism.amp_bandwidth
    rows[:, P_SENS_W] = 2 * np.pi * realism.sensor_bandwidth
    # a switched-off item is all zeros: the kernel then computes exact zero derivatives for its
    # states without a branch (branches in the RK4 stages cost ~8 % of the run time)
    if realism.mode2_kappa > 0:
        rows[:, P_W2] = 2 * np.pi * realism.mode2_freq
        rows[:, P_ZETA2] = realism.mode2_zeta
        rows[:, P_KAPPA2] = realism.mode2_kappa
    if realism.creep_amplitude > 0:
        rows[:, P_CA1] = rows[:, P_CA2] = 0.5 * realism.creep_amplitude
        rows[:, P_CR1], rows[:, P_CR2] = (1.0 / tau for tau in realism.creep_tau)
    rows[:, P_DAC_LSB] = realism.dac_range / 2.0 ** realism.dac_bits if realism.dac_bits > 0 else 0.0
    rows[:, P_ADC_LSB] = realism.adc_range / 2.0 ** realism.adc_bits if realism.adc_bits > 0 else 0.0
    rows[:, P_SLEW] = realism.slew_rate
    rows[:, P_DELAY] = realism.delay_samples
    rows[:, P_NOISE] = realism.noise_rms
    rows[:, P_KC] = realism.contact_stiffness * rows[:, _k]
    rows[:, P_CC] = realism.contact_damping if realism.contact_stiffness > 0 else 0.0
    rows[:, P_XC] = realism.contact_position
    n = len(realism.input_play)
    rows[:, P_NPLAY] = n
    rows[:, P_PLAY_W0] = 1.0 - sum(w for _, w in realism.input_play)
    for i, (radius, weight) in enumerate(realism.input_play):
        rows[:, P_PLAY_R + i] = radius
        rows[:, P_PLAY_W + i] = weight
    return rows


def input_state(P: np.ndarray, u_init: np.ndarray) -> np.ndarray:
    """the (n_ax, N_INPUT_S) input chain state at rest on ``u_init`` [V]: the delay line full of
    ``u_init``, every play operator relaxed on it (so that the plant sees ``u_init`` itself)"""
    n_ax = P.shape[0]
    return np.repeat(np.asarray(u_init, dtype=float).reshape(n_ax, 1), N_INPUT_S, axis=1)


def fastest_rates(P: np.ndarray) -> np.ndarray:
    """the largest magnitude eigenvalue [rad/s] the RK4 integrator must resolve, for each packed row of P
    (n_rows, N_PLANT_P): the platform mode, its damping rate and the realism items' corners that are on"""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    m, k = P[:, _m], P[:, _k]
    with np.errstate(invalid="ignore", divide="ignore"):
        rates = [np.sqrt((k + P[:, P_KC] + 2 * P[:, _b0] * P[:, _s0]) / m), (P[:, _c] + P[:, P_CC]) / m,
                 np.where(P[:, P_AMP_W] > 0, P[:, P_AMP_W], 0.0), np.where(P[:, P_SENS_W] > 0, P[:, P_SENS_W], 0.0),
                 np.where(P[:, P_KAPPA2] > 0, P[:, P_W2], 0.0)]
    return np.max(rates, axis=0)


def fastest_rate(row: np.ndarray) -> float:
    """largest magnitude eigenvalue (rad/s) the RK4 integrator must resolve for this plant row"""
    return float(fastest_rates(row)[0])


@nb.njit(cache=True, inline="always")
def psi_poly(p, x):
    """Psi(x) = psi1 x + psi3 x^3 + psi5 x^5 [N] from a packed stage row"""
    x2 = x * x
    return x * (p[_p1] + x2 * (p[_p3] + x2 * p[_p5]))


@nb.njit(cache=True, inline="always")
def x_true(s):
    """displacement at the sensor point: platform + second mode + creep [m]"""
    return s[SX] + s[SQ] + s[SC1] + s[SC2]


@nb.njit(cache=True, inline="always")
def sensor_out(p, s):
    """analogue sensor output before noise and ADC [m]"""
    if p[P_SENS_W] > 0.0:
        return s[SYS]
    return s[SX] + s[SQ] + s[SC1] + s[SC2]


@nb.njit(cache=True, inline="always")
def plant_deriv(p, x, v, z, q, qd, ua, ys, c1, c2, u, d):
    """time derivative of the plant state (x, v, z, q, qd, ua, ys, c1, c2) as a tuple, under DAC
    voltage ``u`` [V] and external force ``d`` [N]; Eq. (6) plus the realism items (scalar form,
    so that the integrator keeps the state in registers)"""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = plant_deriv_items(p, x, v, z, q, qd, ua, ys, c1, c2, u, d, True, True)
    return a0, a1, a2, a3, a4, a5, a6, a7, a8


@nb.njit(cache=True, inline="always")
def plant_products(p):
    """the products of coefficients of a packed row that :func:`plant_deriv_items` uses, in its order of
    operations: beta1 sigma1, kappa2 w2 w2, 2 zeta2 w2, w2 w2 (the batched RK4 computes them once per run)"""
    w2 = p[P_W2]
    return p[_b1] * p[_s1], p[P_KAPPA2] * w2 * w2, 2.0 * p[P_ZETA2] * w2, w2 * w2


@nb.njit(cache=True, inline="always")
def plant_deriv_items(p, x, v, z, q, qd, ua, ys, c1, c2, u, d, creep, contact):
    """:func:`plant_deriv` with the creep and the contact terms left out when ``creep`` / ``contact`` is
    False (constants: the compiler drops them). Bitwise :func:`plant_deriv` when the item is switched
    off in the row (zeros, ``pack_plant``) and, for creep, c1 = c2 = +0.0: its terms are then exact
    zeros (+0.0 whatever the signs; creep's derivatives keep c1, c2 at +0.0), except on a non-finite
    state, which fails the run in the same step either way."""
    b1s1, k2w2w2, z2w2, w2w2 = plant_products(p)
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = plant_deriv_with(p, b1s1, k2w2w2, z2w2, w2w2, x, v, z, q, qd, ua, ys, c1, c2, u,
                                                          d, creep, contact)
    return a0, a1, a2, a3, a4, a5, a6, a7, a8


@nb.njit(cache=True, inline="always")
def plant_deriv_with(p, b1s1, k2w2w2, z2w2, w2w2, x, v, z, q, qd, ua, ys, c1, c2, u, d, creep, contact):
    """:func:`plant_deriv_items` with the row's products (:func:`plant_products`) given"""
    ue = ua if p[P_AMP_W] > 0.0 else u
    F = p[_gu] * ue
    av = abs(v)
    x2 = x * x
    psi = x * (p[_p1] + x2 * (p[_p3] + x2 * p[_p5]))
    # the contact: a spring-damper that only pushes, while the sensor point is beyond x_c (all
    # zero when off: the force is then exactly 0 whatever the branch)
    dv = F - p[_c] * v - p[_k] * x - psi - p[_b0] * z + b1s1 * av * z
    if contact:
        pen = x + q + c1 + c2 - p[P_XC]
        fc = p[P_KC] * pen + p[P_CC] * (v + qd)
        if pen <= 0.0 or fc < 0.0:
            fc = 0.0
        dv = dv - fc
    dv = (dv + d) / p[_m]
    dz = p[_s0] * v - p[_s1] * av * z
    # the realism items without branches: a switched-off item has zero coefficients in the row
    # (pack_plant), so that its derivatives are exactly zero and its states stay where they are
    # (q, qd of a switched-off mode: the simulator starts them at rest)
    fk = F / p[_k]
    dqd = k2w2w2 * fk - z2w2 * qd - w2w2 * q
    dua = p[P_AMP_W] * (u - ua)
    dc1 = 0.0
    dc2 = 0.0
    if creep:
        dc1 = (p[P_CA1] * fk - c1) * p[P_CR1]
        dc2 = (p[P_CA2] * fk - c2) * p[P_CR2]
    dys = p[P_SENS_W] * (x + q + c1 + c2 - ys)
    return v, dv, dz, qd, dqd, dua, dys, dc1, dc2


@nb.njit(cache=True, inline="always")
def plant_rhs(p, s, u, d, ds):
    """time derivative ``ds`` of the plant state array ``s`` (array form of :func:`plant_deriv`)"""
    r = plant_deriv(p, s[SX], s[SV], s[SZ], s[SQ], s[SQD], s[SUA], s[SYS], s[SC1], s[SC2], u, d)
    for j in range(9):
        ds[j] = r[j]


@nb.njit(cache=True, inline="always")
def rk4_axis(p, s, u, d, h, substeps):
    """``substeps`` RK4 steps of length h [s] of one uncoupled axis, state array ``s`` updated in place,
    under constant DAC voltage u [V] (zero-order hold) and force d [N]"""
    x, v, z, q, qd, ua, ys, c1, c2 = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8]
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        a = plant_deriv(p, x, v, z, q, qd, ua, ys, c1, c2, u, d)
        b = plant_deriv(p, x + hh * a[0], v + hh * a[1], z + hh * a[2], q + hh * a[3], qd + hh * a[4],
                        ua + hh * a[5], ys + hh * a[6], c1 + hh * a[7], c2 + hh * a[8], u, d)
        c = plant_deriv(p, x + hh * b[0], v + hh * b[1], z + hh * b[2], q + hh * b[3], qd + hh * b[4],
                        ua + hh * b[5], ys + hh * b[6], c1 + hh * b[7], c2 + hh * b[8], u, d)
        e = plant_deriv(p, x + h * c[0], v + h * c[1], z + h * c[2], q + h * c[3], qd + h * c[4],
                        ua + h * c[5], ys + h * c[6], c1 + h * c[7], c2 + h * c[8], u, d)
        x += h6 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + e[0])
        v += h6 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + e[1])
        z += h6 * (a[2] + 2.0 * b[2] + 2.0 * c[2] + e[2])
        q += h6 * (a[3] + 2.0 * b[3] + 2.0 * c[3] + e[3])
        qd += h6 * (a[4] + 2.0 * b[4] + 2.0 * c[4] + e[4])
        ua += h6 * (a[5] + 2.0 * b[5] + 2.0 * c[5] + e[5])
        ys += h6 * (a[6] + 2.0 * b[6] + 2.0 * c[6] + e[6])
        c1 += h6 * (a[7] + 2.0 * b[7] + 2.0 * c[7] + e[7])
        c2 += h6 * (a[8] + 2.0 * b[8] + 2.0 * c[8] + e[8])
    s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8] = x, v, z, q, qd, ua, ys, c1, c2


@nb.njit(cache=True, inline="always")
def input_hysteresis(p, u, st):
    """the voltage the plant sees for the held DAC voltage ``u`` [V]: the input-side
    Prandtl-Ishlinskii operator w0 u + sum_i w_i play_{r_i}[u] (``u`` itself when it is off); the
    play operators' outputs live in ``st[N_DELAY:]`` and are updated in place"""
    n = int(p[P_NPLAY])
    if n == 0:
        return u
    acc = p[P_PLAY_W0] * u
    for i in range(n):
        r = p[P_PLAY_R + i]
        y = st[N_DELAY + i]
        if u - r > y:
            y = u - r
        elif u + r < y:
            y = u + r
        st[N_DELAY + i] = y
        acc += p[P_PLAY_W + i] * y
    return acc


@nb.njit(cache=True, inline="always")
def quantize(v, lsb):
    """v rounded to the nearest multiple of the step lsb (halves up; a DAC's or an ADC's quantisation);
    v itself when lsb <= 0"""
    if lsb > 0.0:
        # the floor in floating point (np.floor): a non-finite v stays non-finite (math.floor would go
        # through an int64, which turns NaN and |v / lsb| >= 2**63 into a finite wrong value)
        return np.floor(v / lsb + 0.5) * lsb
    return v
