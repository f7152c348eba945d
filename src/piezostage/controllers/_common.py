"""Compiled helpers shared by the controller kernels, and the notch filter's coefficients."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..errors import ParameterError


@nb.njit(cache=True, inline="always")
def ref_derivatives(s, i0, r, r_dot, r_ddot, dt):
    """Reference derivatives: the given analytic values, or backward differences of the samples.

    Uses state slots s[i0] (previous r), s[i0+1] (previous r_dot estimate), s[i0+2] (samples seen).
    A NaN ``r_dot`` (resp. ``r_ddot``) means "not given": it is replaced by (r_k - r_{k-1})/dt (resp.
    the difference of successive velocity estimates); both are 0 on the first sample.
    """
    n = s[i0 + 2]
    if math.isnan(r_dot):
        rd = (r - s[i0]) / dt if n >= 1.0 else 0.0
    else:
        rd = r_dot
    if math.isnan(r_ddot):
        rdd = (rd - s[i0 + 1]) / dt if n >= 2.0 else 0.0
    else:
        rdd = r_ddot
    s[i0] = r
    s[i0 + 1] = rd
    s[i0 + 2] = n + 1.0
    return rd, rdd


@nb.njit(cache=True, inline="always")
def clip(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@nb.njit(cache=True, inline="always")
def biquad(p, ib, s, iw, x, first):
    """one sample of the biquad with coefficients p[ib:ib+5] = (b0, b1, b2, a1, a2) (a0 = 1) in
    transposed direct form II, state s[iw], s[iw+1]; on the first sample the state starts in the
    steady state of a constant input x (a unit-DC-gain filter such as a notch then passes it)"""
    b0 = p[ib]
    b1 = p[ib + 1]
    b2 = p[ib + 2]
    a1 = p[ib + 3]
    a2 = p[ib + 4]
    if first:
        s[iw] = (b1 - a1 + b2 - a2) * x
        s[iw + 1] = (b2 - a2) * x
    xf = b0 * x + s[iw]
    s[iw] = b1 * x - a1 * xf + s[iw + 1]
    s[iw + 1] = b2 * x - a2 * xf
    return xf


def notch_coefficients(f: float, zeta_zero: float, zeta_pole: float, fs: float) -> tuple:
    """(b0, b1, b2, a1, a2) of N(s) = (s^2 + 2 zeta_zero w s + w^2) / (s^2 + 2 zeta_pole w s + w^2),
    w = 2 pi f, by the bilinear transform pre-warped at w (the discrete notch sits exactly at f)"""
    w = 2 * math.pi * f
    K = w / math.tan(w / (2 * fs))

    def quad(zeta):
        return K * K + 2 * zeta * w * K + w * w, 2 * (w * w - K * K), K * K - 2 * zeta * w * K + w * w

    n0, n1, n2 = quad(zeta_zero)
    d0, d1, d2 = quad(zeta_pole)
    return n0 / d0, n1 / d0, n2 / d0, d1 / d0, d2 / d0


# ---- input-side play hysteresis: its compensation (the inverse Prandtl-Ishlinskii operator) ---------
#: most input-side play operators a controller compensates (= models.twin.MAX_PLAY)
MAX_INPUT_PLAY = 8
#: offsets inside a controller's input-play parameter block (``Layout`` field ``PLAY:IP_SIZE``): the count n,
#: the input's own weight w0 = 1 - sum w_i, then per operator (radii ascending) the radius r_i [V], the
#: weight w_i, the loading-curve slope S_i = w0 + sum_{j<=i} w_j, and the inverse operator's radius r'_i [V]
#: and weight w'_i (Krejci & Kuhnen: r'_i = S_i r_i - sum_{j<=i} w_j r_j, w'_i = -w_i / (S_i S_{i-1}))
IP_N = 0
IP_W0 = 1
IP_R = 2
IP_W = IP_R + MAX_INPUT_PLAY
IP_S = IP_W + MAX_INPUT_PLAY
IP_IR = IP_S + MAX_INPUT_PLAY
IP_IW = IP_IR + MAX_INPUT_PLAY
IP_SIZE = IP_IW + MAX_INPUT_PLAY


@nb.njit(cache=True, inline="always")
def play_inverse(p, ip, s, i_f, w):
    """the voltage u [V] whose input-side play output is ``w`` [V] (the compensation of an identified
    input-side Prandtl-Ishlinskii operator w = w0 u + sum_i w_i F_{r_i}[u]); ``w`` itself when the block
    p[ip:] holds no operator. The inverse is the PI operator of the module constants IP_*, its play
    states derived from the forward operators' outputs s[i_f + i] (s'_i = S_i F_i + sum_{j>i} w_j F_j),
    so the controller keeps only the forward states and they stay consistent with a clipped output
    (update them with :func:`play_forward` of the voltage actually applied)"""
    n = int(p[ip + IP_N])
    if n == 0:
        return w
    u = w / p[ip + IP_W0]
    acc = 0.0
    for j in range(n):
        i = n - 1 - j
        f = s[i_f + i]
        q = p[ip + IP_S + i] * f + acc
        acc += p[ip + IP_W + i] * f
        r = p[ip + IP_IR + i]
        if w - r > q:
            q = w - r
        elif w + r < q:
            q = w + r
        u += p[ip + IP_IW + i] * q
    return u


@nb.njit(cache=True, inline="always")
def play_forward(p, ip, s, i_f, u):
    """the input-side play output w0 u + sum_i w_i F_{r_i}[u] [V] for the applied voltage ``u`` [V],
    updating the play states s[i_f + i]; ``u`` itself when the block p[ip:] holds no operator"""
    n = int(p[ip + IP_N])
    if n == 0:
        return u
    acc = p[ip + IP_W0] * u
    for i in range(n):
        r = p[ip + IP_R + i]
        f = s[i_f + i]
        if u - r > f:
            f = u - r
        elif u + r < f:
            f = u + r
        s[i_f + i] = f
        acc += p[ip + IP_W + i] * f
    return acc


def pack_input_play(input_play) -> np.ndarray:
    """the (IP_SIZE,) parameter block of :func:`play_inverse` / :func:`play_forward` for ``input_play``
    = ((radius [V], weight [-]), ...) (empty: no operator)"""
    from ..models.hysteresis import PrandtlIshlinskii, check_input_play

    out = np.zeros(IP_SIZE)
    pairs = sorted(check_input_play(input_play))
    if not pairs:
        return out
    if len(pairs) > MAX_INPUT_PLAY or len({r for r, _ in pairs}) != len(pairs):
        raise ParameterError(f"input_play: a controller compensates at most {MAX_INPUT_PLAY} play operators of "
                             f"distinct radii, got radii {[r for r, _ in pairs]}")
    r = np.array([q[0] for q in pairs])
    w = np.array([q[1] for q in pairs])
    w0 = 1.0 - float(w.sum())
    inv = PrandtlIshlinskii.from_arrays(w0, w, r).inverse().params
    n = len(pairs)
    out[IP_N], out[IP_W0] = n, w0
    out[IP_R:IP_R + n], out[IP_W:IP_W + n] = r, w
    out[IP_S:IP_S + n] = w0 + np.cumsum(w)
    out[IP_IR:IP_IR + n], out[IP_IW:IP_IW + n] = inv.thresholds, inv.weights
    return out
