"""Compiled kernels of the hysteresis families (private).

Every kernel takes its parameters as float64 scalars or arrays (never closure constants), so new
parameter values never trigger a recompile. Kernels never raise: loops return a status code
(:data:`OK`, :data:`NON_FINITE`) that the Python boundary turns into a
:class:`~piezostage.errors.SimulationError`.

Contents
--------
* hysteresis-friction z-model (METHOD §1.3 Eq. (3), P2 closed form): :func:`hfm_increment`,
  :func:`hfm_simulate`;
* Bouc-Wen z-model driven by its input path: :func:`bw_increment_nu1` (exact, nu = 1),
  :func:`bw_increment_rk4` (general nu), :func:`bw_simulate`;
* Bouc-Wen oscillator of the Noel-Schoukens benchmark, RK4 in time: :func:`bw_oscillator`;
* Prandtl-Ishlinskii play operators: :func:`pi_step` (public, called from controller kernels),
  :func:`pi_simulate`, :func:`play_matrix`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

OK = 0
NON_FINITE = 1

# packed Bouc-Wen oscillator row
OSC_M, OSC_C, OSC_K, OSC_ALPHA, OSC_BETA, OSC_GAMMA, OSC_DELTA, OSC_NU = range(8)
N_OSC_P = 8


# ------------------------------------------------------------------------------------------------
# scalar helpers
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _relax(b, xi):
    """(1 - exp(-b*xi)) / b, continuous at b = 0 where it equals xi; units of ``xi``.

    The solution of dz/dxi = a - b*z over a length ``xi`` is ``z + (a - b*z) * _relax(b, xi)``.
    """
    x = b * xi
    if abs(x) < 1e-8:
        return xi * (1.0 - 0.5 * x)
    return -math.expm1(-x) / b


@nb.njit(cache=True, inline="always")
def _log1p_over(x):
    """log(1 + x) / x, continuous at x = 0 where it equals 1 (x > -1)"""
    if abs(x) < 1e-8:
        return 1.0 - 0.5 * x
    return math.log1p(x) / x


# ------------------------------------------------------------------------------------------------
# hysteresis-friction z-model: dz = sigma0 dx - sigma1 |dx| z
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def hfm_increment(z, dx, sigma0, sigma1):
    """z [m] after a monotone increment ``dx`` [m] of x, exact (METHOD §1.3 P2).

    With s = sign(dx): z_new = s*sigma0/sigma1 + (z - s*sigma0/sigma1) * exp(-sigma1*|dx|), written
    as z + (s*sigma0 - sigma1*z) * (1 - exp(-sigma1*|dx|))/sigma1 so that sigma1 = 0 is exact too.
    ``sigma0`` [-], ``sigma1`` [1/m].
    """
    if dx == 0.0:
        return z
    s = 1.0 if dx > 0.0 else -1.0
    return z + (s * sigma0 - sigma1 * z) * _relax(sigma1, abs(dx))


@nb.njit(cache=True)
def hfm_simulate(x, x_prev, z, sigma0, sigma1, z_out):
    """z [m] along the samples ``x`` [m], each interval taken as a straight (monotone) increment.

    Starts from the state (``x_prev`` [m], ``z`` [m]); writes z after each sample into ``z_out``.
    Returns the status code.
    """
    for k in range(x.shape[0]):
        z = hfm_increment(z, x[k] - x_prev, sigma0, sigma1)
        x_prev = x[k]
        z_out[k] = z
    if not math.isfinite(z):
        return NON_FINITE
    return OK


# ------------------------------------------------------------------------------------------------
# Bouc-Wen z-model driven by its input path y:
#   dz/dy = alpha - beta (gamma sign(dy) |z|^(nu-1) z + delta |z|^nu)
# With xi = |y - y_r| and s = sign(dy) along a monotone stretch:
#   dz/dxi = s alpha - beta |z|^nu (gamma sign(z) + s delta)
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def bw_increment_nu1(z, dy, alpha, beta, gamma, delta):
    """Bouc-Wen z [N] after a monotone increment ``dy`` [m], exact closed form for nu = 1.

    For z of fixed sign sz the ODE in xi is linear, dz/dxi = A - B z with A = s*alpha,
    B = beta*(gamma + s*sz*delta); its exponential solution is used, and the crossing of z = 0
    (where the coefficient B switches) is located exactly. ``alpha`` [N/m], ``beta`` [1/m],
    ``gamma``, ``delta`` [-]. Requires alpha > 0 (z then crosses zero in the direction of dy).
    """
    if dy == 0.0:
        return z
    s = 1.0 if dy > 0.0 else -1.0
    xi = abs(dy)
    a = s * alpha
    if z != 0.0 and (z > 0.0) != (s > 0.0):
        # z has the sign opposite to the motion: it may cross zero inside this increment
        b = beta * (gamma - delta)
        az = abs(z)
        if alpha + b * az > 0.0:  # z moves towards zero
            xi_cross = az / alpha * _log1p_over(b * az / alpha)
            if xi < xi_cross:
                return z + (a - b * z) * _relax(b, xi)
            xi -= xi_cross
            z = 0.0
        else:  # stuck beyond an equilibrium of the opposite sign: never crosses
            return z + (a - b * z) * _relax(b, xi)
    # z has the sign of the motion (or is zero and leaves zero in that direction)
    b = beta * (gamma + delta)
    return z + (a - b * z) * _relax(b, xi)


@nb.njit(cache=True, inline="always")
def _bw_dz_dxi(z, s, alpha, beta, gamma, delta, nu):
    """dz/dxi [N/m] of the Bouc-Wen z-model along a stretch with direction s"""
    az = abs(z)
    azn = az if nu == 1.0 else az ** nu
    sz = 1.0 if z > 0.0 else (-1.0 if z < 0.0 else 0.0)
    return s * alpha - beta * azn * (gamma * sz + s * delta)


@nb.njit(cache=True, inline="always")
def _bw_rk4_step(z, h, s, alpha, beta, gamma, delta, nu):
    k1 = _bw_dz_dxi(z, s, alpha, beta, gamma, delta, nu)
    k2 = _bw_dz_dxi(z + 0.5 * h * k1, s, alpha, beta, gamma, delta, nu)
    k3 = _bw_dz_dxi(z + 0.5 * h * k2, s, alpha, beta, gamma, delta, nu)
    k4 = _bw_dz_dxi(z + h * k3, s, alpha, beta, gamma, delta, nu)
    return z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# 8-point Gauss-Legendre nodes and weights on [-1, 1]
_GL_X = np.array([-0.9602898564975363, -0.7966664774136267, -0.5255324099163290, -0.1834346424956498,
                  0.1834346424956498, 0.5255324099163290, 0.7966664774136267, 0.9602898564975363])
_GL_W = np.array([0.1012285362903763, 0.2223810344533745, 0.3137066458778873, 0.3626837833783620,
                  0.3626837833783620, 0.3137066458778873, 0.2223810344533745, 0.1012285362903763])


@nb.njit(cache=True)
def _bw_xi_to_zero(z, s, alpha, beta, gamma, delta, nu):
    """path length [m] for z to reach 0 from ``z`` (sign opposite to s): integral of dz / f(z) over
    [z, 0] by 8-point Gauss-Legendre; -1 when f does not keep the sign s on the way (no crossing)"""
    total = 0.0
    for i in range(8):
        zi = 0.5 * z * (1.0 - _GL_X[i])      # nodes on [z, 0]
        f = _bw_dz_dxi(zi, s, alpha, beta, gamma, delta, nu)
        if f * s <= 0.0:
            return -1.0
        total += _GL_W[i] / f
    return -0.5 * z * total


@nb.njit(cache=True)
def bw_increment_rk4(z, dy, alpha, beta, gamma, delta, nu, substeps):
    """Bouc-Wen z [N] after a monotone increment ``dy`` [m], classical RK4 in xi = |y - y_r|.

    Uses at least ``substeps`` steps, more when the local rate beta*nu*(|gamma|+|delta|)|z|^(nu-1)
    times the step length would exceed 0.02 (capped at 100000 steps). The crossing of z = 0, where
    the right side is not smooth, is located by quadrature of dxi = dz/f(z) and stepped onto
    exactly. Any nu >= 1 [-].
    """
    if dy == 0.0:
        return z
    s = 1.0 if dy > 0.0 else -1.0
    xi = abs(dy)
    zmax = abs(z) + alpha * xi
    rate = beta * nu * (abs(gamma) + abs(delta)) * (zmax ** (nu - 1.0) if nu != 1.0 else 1.0)
    n = substeps
    need = rate * xi / 0.02
    if need > n:
        n = int(min(need, 100000.0)) + 1
    h = xi / n
    for _ in range(n):
        z_new = _bw_rk4_step(z, h, s, alpha, beta, gamma, delta, nu)
        if z != 0.0 and (z_new == 0.0 or (z_new > 0.0) != (z > 0.0)):
            xc = _bw_xi_to_zero(z, s, alpha, beta, gamma, delta, nu)
            if 0.0 <= xc < h:
                z_new = _bw_rk4_step(0.0, h - xc, s, alpha, beta, gamma, delta, nu)
        z = z_new
    return z


@nb.njit(cache=True)
def bw_simulate(y, y_prev, z, alpha, beta, gamma, delta, nu, substeps, z_out):
    """Bouc-Wen z [N] along the samples ``y`` [m] (straight increments between samples).

    Exact for nu = 1, RK4 (:func:`bw_increment_rk4`) otherwise. Starts from (``y_prev`` [m], ``z``
    [N]); writes z after each sample into ``z_out``; returns the status code.
    """
    exact = nu == 1.0
    for k in range(y.shape[0]):
        dy = y[k] - y_prev
        if exact:
            z = bw_increment_nu1(z, dy, alpha, beta, gamma, delta)
        else:
            z = bw_increment_rk4(z, dy, alpha, beta, gamma, delta, nu, substeps)
        y_prev = y[k]
        z_out[k] = z
        if not math.isfinite(z):
            for j in range(k + 1, y.shape[0]):
                z_out[j] = np.nan
            return NON_FINITE
    return OK


# ------------------------------------------------------------------------------------------------
# Bouc-Wen oscillator: m y'' + c y' + k y + z = u, z' = alpha y' - beta(gamma|y'||z|^(nu-1)z + delta y'|z|^nu)
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _osc_rhs(p, y, v, z, u):
    """(dy/dt [m/s], dv/dt [m/s^2], dz/dt [N/s]) of the Bouc-Wen oscillator under force ``u`` [N]"""
    dv = (u - p[OSC_C] * v - p[OSC_K] * y - z) / p[OSC_M]
    nu = p[OSC_NU]
    az = abs(z)
    if nu == 1.0:
        dz = p[OSC_ALPHA] * v - p[OSC_BETA] * (p[OSC_GAMMA] * abs(v) * z + p[OSC_DELTA] * v * az)
    else:
        azn = az ** nu
        sgn_azn = azn if z >= 0.0 else -azn   # |z|^(nu-1) z
        dz = p[OSC_ALPHA] * v - p[OSC_BETA] * (p[OSC_GAMMA] * abs(v) * sgn_azn + p[OSC_DELTA] * v * azn)
    return v, dv, dz


@nb.njit(cache=True, inline="always")
def _osc_rk4(p, y, v, z, h, u0, um, u1):
    """one classical RK4 step of length ``h`` [s] with the force at its start, middle and end [N]"""
    h2 = 0.5 * h
    a1, b1, c1 = _osc_rhs(p, y, v, z, u0)
    a2, b2, c2 = _osc_rhs(p, y + h2 * a1, v + h2 * b1, z + h2 * c1, um)
    a3, b3, c3 = _osc_rhs(p, y + h2 * a2, v + h2 * b2, z + h2 * c2, um)
    a4, b4, c4 = _osc_rhs(p, y + h * a3, v + h * b3, z + h * c3, u1)
    return (y + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            v + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            z + h / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4))


@nb.njit(cache=True, inline="always")
def _u_quad(u0, um, u1, tau):
    """quadratic through the force at tau = 0, 1/2, 1 of a step, evaluated at ``tau`` [N]"""
    return u0 + tau * (-3.0 * u0 + 4.0 * um - u1) + tau * tau * (2.0 * u0 - 4.0 * um + 2.0 * u1)


@nb.njit(cache=True)
def _hermite_root(x0, d0, x1, d1):
    """a root tau in (0, 1) of the cubic Hermite interpolant with end values x0, x1 (opposite signs)
    and end slopes d0, d1 (per unit tau), by bisection"""
    a = 0.0
    b = 1.0
    pos0 = x0 > 0.0
    for _ in range(60):
        t = 0.5 * (a + b)
        t2 = t * t
        t3 = t2 * t
        hval = ((2.0 * t3 - 3.0 * t2 + 1.0) * x0 + (t3 - 2.0 * t2 + t) * d0
                + (-2.0 * t3 + 3.0 * t2) * x1 + (t3 - t2) * d1)
        if (hval > 0.0) == pos0:
            a = t
        else:
            b = t
    return 0.5 * (a + b)


@nb.njit(cache=True)
def bw_oscillator(p, u_half, h, upsample, x0, out):
    """Integrate the Bouc-Wen oscillator with classical RK4 at step ``h`` [s].

    ``p``: packed row (OSC_* layout, SI units). ``u_half`` [N]: the input force on the half-step
    grid t = j*h/2, j = 0 .. 2*upsample*(n-1). ``x0``: initial (y [m], y' [m/s], z [N]).
    ``out`` (n, 3): the state at the n output instants t_k = k*upsample*h. Returns the status code;
    on a non-finite state the remaining rows are NaN.

    The right side has kinks where y' or z changes sign (|y'|, |z|); a step across such a sign
    change is redone as two RK4 steps split at the crossing, located on the cubic Hermite
    interpolant of the trial step, with the force interpolated quadratically inside the step.
    """
    n = out.shape[0]
    y = x0[0]
    v = x0[1]
    z = x0[2]
    out[0, 0] = y
    out[0, 1] = v
    out[0, 2] = z
    j = 0
    for k in range(1, n):
        for _ in range(upsample):
            u0 = u_half[j]
            um = u_half[j + 1]
            u1 = u_half[j + 2]
            y1, v1, z1 = _osc_rk4(p, y, v, z, h, u0, um, u1)
            cross_v = (v > 0.0 and v1 < 0.0) or (v < 0.0 and v1 > 0.0)
            cross_z = (z > 0.0 and z1 < 0.0) or (z < 0.0 and z1 > 0.0)
            if cross_v or cross_z:
                _, dv0, dz0 = _osc_rhs(p, y, v, z, u0)
                _, dv1, dz1 = _osc_rhs(p, y1, v1, z1, u1)
                tau = 1.0
                if cross_v:
                    tau = _hermite_root(v, h * dv0, v1, h * dv1)
                if cross_z:
                    tau = min(tau, _hermite_root(z, h * dz0, z1, h * dz1))
                uc = _u_quad(u0, um, u1, tau)
                y, v, z = _osc_rk4(p, y, v, z, tau * h, u0, _u_quad(u0, um, u1, 0.5 * tau), uc)
                y, v, z = _osc_rk4(p, y, v, z, (1.0 - tau) * h, uc, _u_quad(u0, um, u1, 0.5 * (1.0 + tau)), u1)
            else:
                y = y1
                v = v1
                z = z1
            j += 2
        if not (math.isfinite(y) and math.isfinite(v) and math.isfinite(z)):
            for i in range(k, n):
                out[i, 0] = np.nan
                out[i, 1] = np.nan
                out[i, 2] = np.nan
            return NON_FINITE
        out[k, 0] = y
        out[k, 1] = v
        out[k, 2] = z
    return OK


# ------------------------------------------------------------------------------------------------
# Prandtl-Ishlinskii: play operators F_r[w](t) = max(w - r, min(w + r, F_r[w](t-)))
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def pi_step(p0, weights, thresholds, states, w):
    """One sample of a Prandtl-Ishlinskii operator: p0*w + sum_i weights[i]*F_{r_i}[w].

    ``p0`` float [output unit / input unit]; ``weights`` (n,) float64 [output unit / input unit];
    ``thresholds`` (n,) float64 r_i >= 0 [input unit]; ``states`` (n,) float64 play outputs
    [input unit], updated in place; ``w`` the new input sample [input unit]. Returns the output
    [output unit]. Callable from other compiled kernels (the B3 controller).
    """
    out = p0 * w
    for i in range(weights.shape[0]):
        r = thresholds[i]
        s = states[i]
        lo = w - r
        hi = w + r
        if s < lo:
            s = lo
        elif s > hi:
            s = hi
        states[i] = s
        out += weights[i] * s
    return out


@nb.njit(cache=True)
def pi_simulate(p0, weights, thresholds, states, w, out):
    """Prandtl-Ishlinskii output along the samples ``w`` into ``out``; ``states`` updated in place"""
    for k in range(w.shape[0]):
        out[k] = pi_step(p0, weights, thresholds, states, w[k])


@nb.njit(cache=True)
def play_matrix(thresholds, states, w, out):
    """Play-operator outputs F_{r_i}[w] [input unit] along ``w`` into ``out`` (len(w), n)"""
    n = thresholds.shape[0]
    for k in range(w.shape[0]):
        wk = w[k]
        for i in range(n):
            r = thresholds[i]
            s = states[i]
            if s < wk - r:
                s = wk - r
            elif s > wk + r:
                s = wk + r
            states[i] = s
            out[k, i] = s
