"""High-gain observer (HGO) of position and velocity from position-only measurements (METHOD §2.1).

Continuous form (Esfandiari & Khalil 1992), double pole at -p_o::

    dx1/dt = x2 + 2 p_o (y - x1),   dx2/dt = p_o^2 (y - x1)

Discrete forms: explicit Euler (default; double discrete pole at 1 - p_o T_s, stable for
p_o T_s < 2, keep p_o T_s <= 1) and the alpha-beta predictor-corrector with double pole
lambda0 = 1 - p_o T_s. The controller kernels inline the same update
(:func:`piezostage.observers._kernels.hgo_update`).
"""

from __future__ import annotations

import numpy as np

from .._validation import choice, finite_array, real
from ..errors import ParameterError
from ._kernels import HGO_ALPHA_BETA, HGO_EULER, hgo_run

__all__ = ["HGO", "HGO_METHODS", "hgo_matrices", "hgo_noise_rms"]

HGO_METHODS = {"euler": HGO_EULER, "alpha-beta": HGO_ALPHA_BETA}


def hgo_matrices(p_o: float, dt: float, method: str = "euler") -> tuple[np.ndarray, np.ndarray]:
    """(F, G) of the discrete HGO as a linear system x_hat_{k+1} = F x_hat_k + G y_k"""
    p_o = real("p_o", p_o, positive=True)
    dt = real("dt", dt, positive=True)
    choice("method", method, tuple(HGO_METHODS))
    if method == "euler":
        F = np.array([[1 - 2 * p_o * dt, dt], [-p_o**2 * dt, 1.0]])
        G = np.array([2 * p_o * dt, p_o**2 * dt])
    else:
        lam = 1 - p_o * dt
        al, be = 1 - lam**2, (1 - lam) ** 2
        F = np.array([[(1 - al), (1 - al) * dt], [-be / dt, 1 - be]])
        G = np.array([al, be / dt])
    return F, G


def hgo_noise_rms(p_o: float, dt: float, noise_rms: float, method: str = "euler") -> float:
    """RMS of the velocity estimate [m/s] caused by white measurement noise of RMS ``noise_rms`` [m]
    per sample (stationary variance from the discrete Lyapunov equation).

    ``p_o``: observer pole [rad/s]; ``dt``: sample period [s]; ``method``: "euler" or "alpha-beta".
    """
    F, G = hgo_matrices(p_o, dt, method)
    rho = float(np.max(np.abs(np.linalg.eigvals(F))))
    if rho >= 1.0:
        raise ParameterError(f"the HGO is unstable at p_o*dt = {p_o * dt:.3g} (needs < 2)")
    sigma = real("noise_rms", noise_rms, nonnegative=True)
    # sum of the squared impulse response of x2_hat (well conditioned, unlike the Lyapunov solve
    # with its mixed m and m/s scaling); enough terms for rho^n < 1e-12
    n = int(min(1e6, max(50, np.ceil(np.log(1e-12) / np.log(max(rho, 1e-3))))))
    acc, g = 0.0, G.copy()
    for _ in range(n):
        acc += g[1] ** 2
        g = F @ g
    return float(sigma * np.sqrt(acc))


class HGO:
    """Standalone high-gain observer; ``update(y) -> (x1_hat, x2_hat)``, ``run(y) -> (n, 2)``.

    ``p_o`` observer pole [rad/s], ``dt`` sample period [s], ``method`` "euler" or "alpha-beta".
    The first sample initialises x1_hat = y, x2_hat = 0 (stage at rest).
    """

    def __init__(self, p_o: float, dt: float, *, method: str = "euler"):
        self.p_o = real("p_o", p_o, positive=True)
        self.dt = real("dt", dt, positive=True)
        self.method = choice("method", method, tuple(HGO_METHODS))
        if self.p_o * self.dt >= 2.0:
            raise ParameterError(f"p_o*dt must be < 2 for a stable HGO, got {self.p_o * self.dt:.3g}")
        self.reset()

    def reset(self) -> None:
        self._s = np.zeros(2)
        self._started = False

    @property
    def state(self) -> np.ndarray:
        """(x1_hat [m], x2_hat [m/s])"""
        return self._s.copy()

    def run(self, y) -> np.ndarray:
        """feed the samples ``y`` [m]; returns (n, 2) estimates (x1_hat, x2_hat) after each sample"""
        y = finite_array("y", y, ndim=1)
        out = np.empty((y.shape[0], 2))
        self._started = bool(hgo_run(self._s, y, self.p_o, self.dt, HGO_METHODS[self.method], self._started, out))
        return out

    def update(self, y: float) -> tuple[float, float]:
        """one sample y [m] -> (x1_hat [m], x2_hat [m/s])"""
        out = self.run(np.array([real("y", y)]))
        return float(out[0, 0]), float(out[0, 1])

    def __repr__(self):
        return f"HGO(p_o={self.p_o!r}, dt={self.dt!r}, method={self.method!r})"
