"""Compiled helpers shared by the controller kernels, and the notch filter's coefficients."""

from __future__ import annotations

import math

import numba as nb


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
