"""Compiled observer updates (METHOD §2), inlined into the controller kernels.

Every function works on a slice of the caller's state vector ``s`` starting at index ``i0`` (the
same convention as ``controllers._common.ref_derivatives``), so a controller kernel keeps all of
its state in one float64 array. Gains arrive as plain floats read from the packed parameter
vector: a new gain never triggers a recompilation. All functions are ``njit(cache=True,
inline="always")``. **These signatures are stable; other kernels (the baselines) import them.**

``hgo_start(s, i0, y)``
    initialise the high-gain observer on the first sample: s[i0] = x1_hat = y [m],
    s[i0+1] = x2_hat = 0 [m/s] (the stage is assumed at rest).

``hgo_update(s, i0, y, p_o, dt, method) -> x2_hat``
    one step of the kinematic high-gain observer with double pole -p_o [rad/s] (§2.1), sample
    period ``dt`` [s], newest measurement ``y`` [m]. State s[i0] = x1_hat [m], s[i0+1] = x2_hat
    [m/s], updated in place; returns the new x2_hat [m/s].
    ``method`` 0.0 = explicit Euler (default; nu = y - x1_hat of the previous estimate,
    x1 += dt (x2 + 2 p_o nu), x2 += dt p_o^2 nu; double discrete pole at 1 - p_o dt);
    ``method`` 1.0 = alpha-beta predictor-corrector with double pole lambda0 = 1 - p_o dt
    (alpha = 1 - lambda0^2, beta = (1 - lambda0)^2).

``levant_start(s, i0, y)``
    initialise Levant's differentiator: s[i0] = zeta0 = y [m], s[i0+1] = zeta1 = 0 [m/s].

``levant_update(s, i0, y, L, lam1, lam0, dt) -> v_hat``
    one explicit-Euler step of Levant's first-order robust exact differentiator (§2.1) with
    Lipschitz constant ``L`` [m/s^2] and gains lam1 (1.5), lam0 (1.1). State s[i0] = zeta0 [m],
    s[i0+1] = zeta1 [m/s]; returns the new zeta1 [m/s].

``dual_observer_update(s, i0, v_hat, sv, sigma0, sigma1, l0, l1, z_bound, dt)``
    one semi-implicit (linearly implicit) Euler step of the dual friction observer (§2.2, §4 step 6)
    with projection onto [-z_bound, z_bound] [m]. State s[i0] = z0_hat [m], s[i0+1] = z1_hat [m].
    ``v_hat`` velocity estimate [m/s], ``sv`` sliding variable [m/s], ``sigma0`` [-], ``sigma1``
    [1/m], ``l0`` [-], ``l1`` [s/m]::

        z0 <- clip((z0 + dt (sigma0 v - l0 sv)) / (1 + dt sigma1 |v|))
        z1 <- clip((z1 + dt (sigma0 v + l1 |v| sv)) / (1 + dt sigma1 |v|))

``hysteresis_force(z0, z1, v_hat, beta0, beta1, sigma1) -> F_z``
    the observed hysteresis force beta0 z0 - beta1 sigma1 |v| z1 [N].
"""

from __future__ import annotations

import math

import numba as nb

__all__ = ["hgo_start", "hgo_update", "levant_start", "levant_update", "dual_observer_update",
           "hysteresis_force", "HGO_EULER", "HGO_ALPHA_BETA"]

#: ``method`` codes of :func:`hgo_update`
HGO_EULER = 0.0
HGO_ALPHA_BETA = 1.0


@nb.njit(cache=True, inline="always")
def hgo_start(s, i0, y):
    s[i0] = y
    s[i0 + 1] = 0.0


@nb.njit(cache=True, inline="always")
def hgo_update(s, i0, y, p_o, dt, method):
    x1 = s[i0]
    x2 = s[i0 + 1]
    if method == 0.0:
        nu = y - x1
        s[i0] = x1 + dt * (x2 + 2.0 * p_o * nu)
        x2 = x2 + dt * p_o * p_o * nu
    else:
        lam = 1.0 - p_o * dt
        alpha = 1.0 - lam * lam
        beta = (1.0 - lam) * (1.0 - lam)
        x1m = x1 + dt * x2
        nu = y - x1m
        s[i0] = x1m + alpha * nu
        x2 = x2 + beta / dt * nu
    s[i0 + 1] = x2
    return x2


@nb.njit(cache=True, inline="always")
def levant_start(s, i0, y):
    s[i0] = y
    s[i0 + 1] = 0.0


@nb.njit(cache=True, inline="always")
def levant_update(s, i0, y, L, lam1, lam0, dt):
    z0 = s[i0]
    z1 = s[i0 + 1]
    err = z0 - y
    sg = 1.0 if err > 0.0 else (-1.0 if err < 0.0 else 0.0)
    s[i0] = z0 + dt * (-lam1 * math.sqrt(L * abs(err)) * sg + z1)
    z1 = z1 - dt * lam0 * L * sg
    s[i0 + 1] = z1
    return z1


@nb.njit(cache=True, inline="always")
def dual_observer_update(s, i0, v_hat, sv, sigma0, sigma1, l0, l1, z_bound, dt):
    av = abs(v_hat)
    den = 1.0 + dt * sigma1 * av
    z0 = (s[i0] + dt * (sigma0 * v_hat - l0 * sv)) / den
    z1 = (s[i0 + 1] + dt * (sigma0 * v_hat + l1 * av * sv)) / den
    if z0 > z_bound:
        z0 = z_bound
    elif z0 < -z_bound:
        z0 = -z_bound
    if z1 > z_bound:
        z1 = z_bound
    elif z1 < -z_bound:
        z1 = -z_bound
    s[i0] = z0
    s[i0 + 1] = z1


@nb.njit(cache=True, inline="always")
def hysteresis_force(z0, z1, v_hat, beta0, beta1, sigma1):
    return beta0 * z0 - beta1 * sigma1 * abs(v_hat) * z1


# ------------------------------------------------------------------------------------------------
# batch runners for the standalone Python classes (not used by the controller kernels)
# ------------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def hgo_run(s, y, p_o, dt, method, started, out):
    """run the HGO over the samples ``y``; out[k] = (x1_hat, x2_hat) after sample k; returns started"""
    for k in range(y.shape[0]):
        if not started:
            hgo_start(s, 0, y[k])
            started = True
        hgo_update(s, 0, y[k], p_o, dt, method)
        out[k, 0] = s[0]
        out[k, 1] = s[1]
    return started


@nb.njit(cache=True)
def levant_run(s, y, L, lam1, lam0, dt, started, out):
    """run Levant's differentiator over ``y``; out[k] = (zeta0, zeta1) after sample k; returns started"""
    for k in range(y.shape[0]):
        if not started:
            levant_start(s, 0, y[k])
            started = True
        levant_update(s, 0, y[k], L, lam1, lam0, dt)
        out[k, 0] = s[0]
        out[k, 1] = s[1]
    return started


@nb.njit(cache=True)
def dual_run(s, v_hat, sv, sigma0, sigma1, l0, l1, z_bound, dt, out):
    """run the dual observer over the inputs ``v_hat``, ``sv``; out[k] = (z0_hat, z1_hat)"""
    for k in range(v_hat.shape[0]):
        dual_observer_update(s, 0, v_hat[k], sv[k], sigma0, sigma1, l0, l1, z_bound, dt)
        out[k, 0] = s[0]
        out[k, 1] = s[1]
