"""Levant's robust exact differentiator (first order), explicit Euler at T_s (METHOD §2.1)::

    dzeta0/dt = -lam1 L^(1/2) |zeta0 - y|^(1/2) sign(zeta0 - y) + zeta1
    dzeta1/dt = -lam0 L sign(zeta0 - y)

with lam1 = 1.5, lam0 = 1.1 and L >= sup|x''| [m/s^2]. Velocity accuracy under noise amplitude eta
is O(sqrt(L eta)); worse than the HGO against white sensor noise, offered as an option.
"""

from __future__ import annotations

import numpy as np

from .._validation import finite_array, real
from ._kernels import levant_run

__all__ = ["LevantDifferentiator"]


class LevantDifferentiator:
    """Standalone differentiator; ``update(y) -> (zeta0, zeta1)``, ``run(y) -> (n, 2)``.

    ``L`` Lipschitz constant of the derivative [m/s^2], ``dt`` [s]. The first sample initialises
    zeta0 = y, zeta1 = 0.

    ``lam1``, ``lam0``: the differentiator's gains (1.5 and 1.1, Levant's choice for order 1).
    """

    def __init__(self, L: float, dt: float, *, lam1: float = 1.5, lam0: float = 1.1):
        self.L = real("L", L, positive=True)
        self.dt = real("dt", dt, positive=True)
        self.lam1 = real("lam1", lam1, positive=True)
        self.lam0 = real("lam0", lam0, positive=True)
        self.reset()

    def reset(self) -> None:
        self._s = np.zeros(2)
        self._started = False

    @property
    def state(self) -> np.ndarray:
        """(zeta0 [m], zeta1 [m/s])"""
        return self._s.copy()

    def run(self, y) -> np.ndarray:
        """feed the samples ``y`` [m]; returns (n, 2) estimates (zeta0 [m], zeta1 [m/s]) after each sample"""
        y = finite_array("y", y, ndim=1)
        out = np.empty((y.shape[0], 2))
        self._started = bool(levant_run(self._s, y, self.L, self.lam1, self.lam0, self.dt, self._started, out))
        return out

    def update(self, y: float) -> tuple[float, float]:
        """one sample ``y`` [m] -> (zeta0 [m], zeta1 [m/s])"""
        out = self.run(np.array([real("y", y)]))
        return float(out[0, 0]), float(out[0, 1])

    def __repr__(self):
        return f"LevantDifferentiator(L={self.L!r}, dt={self.dt!r})"
