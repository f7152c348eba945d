"""Quasi-static equilibria of the stage model (Eq. (6) with x' = x'' = 0): where the platform rests
for a held voltage, and the band of displacements it can hold at all (METHOD §1.3 P4)."""

from __future__ import annotations

import functools

from .params import StageParams

__all__ = ["static_displacement", "reachable_band"]


def static_displacement(params: StageParams, force: float) -> float:
    """the displacement x >= 0 [m] at which the spring and the stiffness polynomial balance
    ``force`` [N]: k x + Psi(x) = force (bisection; monotone for psi3, psi5 >= 0). 0 for force <= 0.

    ``params``: the axis's :class:`StageParams`.
    """
    if force <= 0:
        return 0.0
    lo, hi = 0.0, force / params.k

    def residual(x: float) -> float:
        return params.k * x + float(params.Psi(x)) - force

    while residual(hi) < 0 and hi < 1.0:  # softening polynomial: widen the bracket
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if residual(mid) > 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def reachable_band(params: StageParams) -> tuple[float, float]:
    """(lowest, highest) displacement [m] the stage can hold in quasi-static operation.

    Bottom: the loop offset of P4 -- on the descending branch with the friction state saturated
    (z = -sigma0/sigma1), u = u_min leaves the platform at k x + Psi(x) = beta0 sigma0/sigma1 + g_u u_min.
    Top: the ascending branch (z = +sigma0/sigma1) at u = u_max.

    >>> from piezostage.models import StageParams
    >>> low, high = reachable_band(StageParams())
    >>> round(low * 1e6, 2), 78 < high * 1e6 < 84
    (7.27, True)

    ``params``: the axis's nominal :class:`StageParams`.
    """
    try:
        return _band(params)
    except TypeError:  # parameters that cannot be a memo key (not hashable)
        return _band.__wrapped__(params)


@functools.lru_cache(maxsize=64)
def _band(params) -> tuple[float, float]:
    """:func:`reachable_band`, memoised on the (frozen, hashable) parameters: every controller built from the
    same nominal model (a design search builds many) asks for the same band, 400 bisection steps each"""
    zf = params.beta0 * params.z_sat if params.sigma1 > 0 else 0.0
    low = static_displacement(params, zf + params.g_u * params.u_min)
    high = static_displacement(params, params.g_u * params.u_max - zf)
    return low, high
