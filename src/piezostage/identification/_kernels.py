"""Compiled open-loop simulators used by the estimators (private).

They share their equations with the rest of the package: the full hfm model integrates
``models._kernels.plant_rhs`` (Eq. (6)) with RK4, the quasi-static models step the exact
rate-independent z-updates of ``models.hysteresis._kernels`` (``hfm_increment``,
``bw_increment_nu1``/``bw_increment_rk4``). Parameters arrive as arrays, so a new parameter value
never recompiles. Kernels never raise; they return a status (:data:`OK`, :data:`NON_FINITE`,
:data:`DIVERGED`).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..models._kernels import plant_deriv
from ..models.hysteresis._kernels import bw_increment_nu1, bw_increment_rk4, hfm_increment

OK = 0
NON_FINITE = 1
DIVERGED = 2
#: |x| beyond this [m] counts as divergence of a candidate model
X_LIMIT = 1.0

QS_HFM = 0
QS_BW = 1


@nb.njit(cache=True, inline="always")
def _deriv3(row, x, v, z, u):
    """(x', v', z') of Eq. (6) for the bare stage (the realism block of ``row`` zero): the twin's own
    ``plant_deriv`` with the realism states at rest"""
    r = plant_deriv(row, x, v, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, u, 0.0)
    return r[0], r[1], r[2]


@nb.njit(cache=True)
def hfm_open_loop(row, uin, zoh, h, substeps, x0, out, frac, u_before):
    """Eq. (6) open loop, RK4 with step ``h`` [s] and ``substeps`` steps per sample.

    ``row``: packed plant row (``models._kernels`` layout, realism block zero). ``zoh`` true:
    ``uin`` (n,) is u_k [V], held on [t_k, t_k+1), delayed by ``frac`` (0 <= frac < 1) of a sample:
    on [t_k, t_k + frac*dt) the previous value uin[k-1] (``u_before`` for k = 0) is still held. The
    switching instant is integrated exactly (the RK4 step it falls in is split in two), so the
    output is a smooth function of ``frac``. Otherwise ``uin`` is the input on the half-step grid
    t = j*h/2, j = 0 .. 2*substeps*(n-1) (already delayed; ``frac`` unused). ``x0`` (3,): x [m],
    v [m/s], z [m] at t_0. ``out`` (n, 3): (x, v, z) at t_k; row 0 is ``x0``. Returns the status;
    on failure the remaining rows are NaN. The state is kept in scalars (registers).
    """
    n = out.shape[0]
    x = x0[0]
    v = x0[1]
    z = x0[2]
    out[0, 0] = x
    out[0, 1] = v
    out[0, 2] = z
    # the switching instant of the delayed hold: after a fraction a_sw of RK4 step j_sw, which is
    # split into two segments (substeps + 1 segments per sample)
    split = zoh and frac > 0.0
    pos = frac * substeps
    j_sw = int(math.floor(pos))
    a_sw = pos - j_sw
    if j_sw >= substeps:
        j_sw = substeps - 1
        a_sw = 1.0
    n_seg = substeps + 1 if split else substeps
    u_new = 0.0
    u_old = u_before
    j = 0
    for k in range(1, n):
        if zoh:
            u_new = uin[k - 1]
            u_old = u_before if k == 1 else uin[k - 2]
        for i_s in range(n_seg):
            hh = h
            if not zoh:
                u0 = uin[j]
                um = uin[j + 1]
                u1 = uin[j + 2]
                j += 2
            else:
                uu = u_new
                if split:
                    if i_s < j_sw:
                        uu = u_old
                    elif i_s == j_sw:
                        uu = u_old
                        hh = a_sw * h
                    elif i_s == j_sw + 1:
                        hh = h - a_sw * h
                u0 = uu
                um = uu
                u1 = uu
            h2 = 0.5 * hh
            ax, av, az = _deriv3(row, x, v, z, u0)
            bx, bv, bz = _deriv3(row, x + h2 * ax, v + h2 * av, z + h2 * az, um)
            cx, cv, cz = _deriv3(row, x + h2 * bx, v + h2 * bv, z + h2 * bz, um)
            dx, dv, dz = _deriv3(row, x + hh * cx, v + hh * cv, z + hh * cz, u1)
            h6 = hh / 6.0
            x += h6 * (ax + 2.0 * bx + 2.0 * cx + dx)
            v += h6 * (av + 2.0 * bv + 2.0 * cv + dv)
            z += h6 * (az + 2.0 * bz + 2.0 * cz + dz)
        if not (math.isfinite(x) and math.isfinite(v) and math.isfinite(z)) or abs(x) > X_LIMIT:
            for i in range(k, n):
                out[i, 0] = np.nan
                out[i, 1] = np.nan
                out[i, 2] = np.nan
            return NON_FINITE if not math.isfinite(x) else DIVERGED
        out[k, 0] = x
        out[k, 1] = v
        out[k, 2] = z
    return OK


# ------------------------------------------------------------------------------------------------
# quasi-static (rate-independent) models: x + p3 x^3 + cz * z(x) = G u, z driven by the path of x
#   hfm: q = [G, p3, cz, sigma1]            z' = x' - sigma1 |x'| z       (sigma0 = 1)
#   bw : q = [G, p3, cz, A, gamma, delta, nu]  z' = A x' - (gamma |x'| |z|^(nu-1) z + delta x' |z|^nu)
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _z_end(kind, q, zp, dx, s):
    """z after the straight increment dx, and dz/dx at its end (direction s)"""
    if kind == QS_HFM:
        z = hfm_increment(zp, dx, 1.0, q[3])
        return z, 1.0 - q[3] * s * z
    A = q[3]
    g = q[4]
    d = q[5]
    nu = q[6]
    if nu == 1.0:
        z = bw_increment_nu1(zp, dx, A, 1.0, g, d)
        return z, A - g * s * z - d * abs(z)
    z = bw_increment_rk4(zp, dx, A, 1.0, g, d, nu, 4)
    az = abs(z) ** nu
    sz = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
    return z, A - az * (g * s * sz + d)


@nb.njit(cache=True, inline="always")
def _resid(q, x, z, w):
    return x + q[1] * x * x * x + q[2] * z - w


@nb.njit(cache=True)
def qs_step(kind, q, w, xp, zp):
    """solve x + p3 x^3 + cz z(x) = w along the straight increment from (xp, zp); returns (x, z, ok)"""
    r0 = _resid(q, xp, zp, w)
    if r0 == 0.0:
        return xp, zp, True
    s = 1.0 if r0 < 0.0 else -1.0
    scale = abs(xp) + abs(w) + 1e-30
    # slope at the start in direction s
    _, dz0 = _z_end(kind, q, zp, 0.0, s)
    slope = 1.0 + 3.0 * q[1] * xp * xp + q[2] * dz0
    if not slope > 1e-6:
        slope = 1.0
    # bracket: G(xi) = s * R(xp + s xi), G(0) < 0
    lo = 0.0
    hi = abs(r0) / slope
    ok = False
    for _ in range(80):
        x = xp + s * hi
        z, _ = _z_end(kind, q, zp, s * hi, s)
        g = s * _resid(q, x, z, w)
        if not math.isfinite(g):
            return math.nan, math.nan, False
        if g >= 0.0:
            ok = True
            break
        lo = hi
        hi *= 2.0
    if not ok:
        return math.nan, math.nan, False
    xi = hi
    tol = 1e-14 * scale
    z = zp
    for _ in range(100):
        x = xp + s * xi
        z, dz = _z_end(kind, q, zp, s * xi, s)
        g = s * _resid(q, x, z, w)
        if g > 0.0:
            hi = xi
        else:
            lo = xi
        dg = 1.0 + 3.0 * q[1] * x * x + q[2] * dz
        step = -g / dg if dg > 0.0 else math.nan
        nxt = xi + step
        if not (math.isfinite(nxt) and lo < nxt < hi):
            nxt = 0.5 * (lo + hi)
        if abs(nxt - xi) <= tol or hi - lo <= tol:
            xi = nxt
            break
        xi = nxt
    x = xp + s * xi
    z, _ = _z_end(kind, q, zp, s * xi, s)
    return x, z, True


@nb.njit(cache=True)
def qs_simulate(kind, q, u, x0, z0, out):
    """quasi-static model along the input samples ``u``: ``out`` (n, 2) = (x [m], z) after each
    sample, from the state (x0, z0); returns the status"""
    xp = x0
    zp = z0
    G = q[0]
    n = u.shape[0]
    for k in range(n):
        x, z, ok = qs_step(kind, q, G * u[k], xp, zp)
        if not ok or not math.isfinite(x) or abs(x) > X_LIMIT:
            for i in range(k, n):
                out[i, 0] = np.nan
                out[i, 1] = np.nan
            return NON_FINITE
        out[k, 0] = x
        out[k, 1] = z
        xp = x
        zp = z
    return OK


# ------------------------------------------------------------------------------------------------
# rate-dependent play operators: F_i(t) = max(u - R_i, min(u + R_i, F_i(t-))) with the radius
# R_i(t) = r_i (1 + c |du/dt|), du/dt the backward difference of the samples
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def rate_play_matrix(thresholds, c, states, u, u_before, dt, out):
    """rate-dependent play outputs along the samples ``u`` [input unit] into ``out`` (len(u), n).

    ``thresholds`` (n,) r_i >= 0 [input unit]; ``c`` [s / input unit] the radii's relative growth
    per unit input rate;
    ``states`` (n,) the play outputs before u[0] [input unit], updated in place; ``u_before`` the
    sample before u[0] (the rate at u[0] is |u[0] - u_before| / dt); ``dt`` [s] the sample period."""
    n = thresholds.shape[0]
    up = u_before
    for k in range(u.shape[0]):
        uk = u[k]
        grow = 1.0 + c * abs(uk - up) / dt
        up = uk
        for i in range(n):
            r = thresholds[i] * grow
            s = states[i]
            if s < uk - r:
                s = uk - r
            elif s > uk + r:
                s = uk + r
            states[i] = s
            out[k, i] = s
