"""Dual observer of the unmeasurable friction state z (METHOD §2.2).

Two copies of the z-dynamics, one per z-dependent term of Eq. (6), each with its own correction
driven by the integral sliding variable s::

    dz0/dt = sigma0 v - sigma1 |v| z0 - l0 s
    dz1/dt = sigma0 v - sigma1 |v| z1 + l1 |v| s
    F_z    = beta0 z0 - beta1 sigma1 |v| z1

The signs make the cross terms s*z_tilde cancel in V = s^2/2 + beta0/(2 m l0) z0~^2
+ beta1 sigma1/(2 m l1) z1~^2. Discretised by semi-implicit Euler with projection onto
+-z_bound (default 1.5 sigma0/sigma1), exactly as inlined in the AISMC kernel.
"""

from __future__ import annotations

import numpy as np

from .._validation import finite_array, real
from ..errors import ParameterError
from ..models.params import StageParams
from ._kernels import dual_run, hysteresis_force

__all__ = ["DualObserver", "lyapunov_function", "lyapunov_derivative"]


class DualObserver:
    """Standalone dual observer for a nominal model ``params``; ``update(v_hat, s) -> (z0, z1)``.

    ``l0`` [-], ``l1`` [s/m] correction gains, ``dt`` [s], ``z_bound`` projection bound [m]
    (default 1.5 sigma0/sigma1). Starts in the virgin state z0 = z1 = 0.
    """

    def __init__(self, params: StageParams, *, l0: float, l1: float, dt: float, z_bound: float | None = None):
        if not isinstance(params, StageParams):
            raise ParameterError(f"params must be a StageParams, got {type(params).__name__}")
        self.params = params
        self.l0 = real("l0", l0, nonnegative=True)
        self.l1 = real("l1", l1, nonnegative=True)
        self.dt = real("dt", dt, positive=True)
        zb = 1.5 * params.z_sat if z_bound is None else z_bound
        self.z_bound = real("z_bound", zb, positive=True)
        self.reset()

    def reset(self, z0: float = 0.0, z1: float = 0.0) -> None:
        """restart from ``z0``, ``z1`` [m] (default the virgin state 0, 0)"""
        self._s = np.array([real("z0", z0), real("z1", z1)])

    @property
    def state(self) -> np.ndarray:
        """(z0_hat, z1_hat) [m]"""
        return self._s.copy()

    def run(self, v_hat, s) -> np.ndarray:
        """feed velocity estimates [m/s] and sliding-variable samples [m/s]; returns (n, 2) estimates

        ``v_hat``: the velocity estimates, ``s``: the sliding-variable samples (one per velocity).
        """
        v = finite_array("v_hat", v_hat, ndim=1)
        sv = finite_array("s", s, ndim=1)
        if v.shape != sv.shape:
            raise ParameterError(f"v_hat and s must have one shape, got {v.shape} and {sv.shape}")
        out = np.empty((v.shape[0], 2))
        p = self.params
        dual_run(self._s, v, sv, p.sigma0, p.sigma1, self.l0, self.l1, self.z_bound, self.dt, out)
        return out

    def update(self, v_hat: float, s: float) -> tuple[float, float]:
        """one sample: velocity estimate ``v_hat`` [m/s], sliding variable ``s`` [m/s] -> (z0_hat, z1_hat) [m]"""
        out = self.run(np.array([real("v_hat", v_hat)]), np.array([real("s", s)]))
        return float(out[0, 0]), float(out[0, 1])

    def force(self, v_hat: float) -> float:
        """observed hysteresis force beta0 z0 - beta1 sigma1 |v| z1 [N] at the current state

        ``v_hat``: the velocity estimate [m/s].
        """
        p = self.params
        return float(hysteresis_force(self._s[0], self._s[1], float(v_hat), p.beta0, p.beta1, p.sigma1))

    def __repr__(self):
        return f"DualObserver(l0={self.l0!r}, l1={self.l1!r}, dt={self.dt!r})"


def lyapunov_function(s, z_err0, z_err1, params: StageParams, l0: float, l1: float):
    """V = s^2/2 + beta0/(2 m l0) z0~^2 + beta1 sigma1/(2 m l1) z1~^2 (METHOD §2.2), elementwise

    ``s`` sliding variable [m/s]; ``z_err0``, ``z_err1`` the two observers' errors [m];
    ``params`` the :class:`StageParams`; ``l0``, ``l1`` the observer gains.
    """
    p = params
    s, e0, e1 = (np.asarray(a, dtype=float) for a in (s, z_err0, z_err1))
    return 0.5 * s**2 + p.beta0 / (2 * p.m * l0) * e0**2 + p.beta1 * p.sigma1 / (2 * p.m * l1) * e1**2


def lyapunov_derivative(v, z_err0, z_err1, params: StageParams, l0: float, l1: float):
    """dV/dt = -(beta0 sigma1/(m l0)) |v| z0~^2 - (beta1 sigma1^2/(m l1)) |v| z1~^2 <= 0 with exact
    velocity ``v`` and exact parameters (no contribution of the switching term)

    ``v`` velocity [m/s]; ``z_err0``, ``z_err1`` the two observers' errors [m]; ``params`` the
    :class:`StageParams`; ``l0``, ``l1`` the observer gains.
    """
    p = params
    v, e0, e1 = (np.asarray(a, dtype=float) for a in (v, z_err0, z_err1))
    return -(p.beta0 * p.sigma1 / (p.m * l0)) * np.abs(v) * e0**2 - (p.beta1 * p.sigma1**2 / (p.m * l1)) * np.abs(v) * e1**2
