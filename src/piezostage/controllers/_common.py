"""Compiled helpers shared by the controller kernels."""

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
