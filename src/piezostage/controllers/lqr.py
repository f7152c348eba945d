"""Nominal optimal control of the double-integrator error system (METHOD §3.3).

The nominal error dynamics are eps' = A eps + B v0 with A = [[0, 1], [0, 0]], B = [0, 1]^T and
eps = [e1, e2] (e = x - x_d, in m and m/s); v0 [m/s^2] = -K eps with K = [k1 (1/s^2), k2 (1/s)].

(a) Infinite-horizon LQR, J = int (eps^T Q eps + r v0^2) dt, Q = diag(q1, q2). The Riccati
    solution is in closed form, k1 = sqrt(q1/r), k2 = sqrt(q2/r + 2 k1); parametrised by the
    closed-loop natural frequency f_n [Hz] and damping zeta (>= 1/sqrt(2)):
    q1 = w_n^4 r, q2 = (4 zeta^2 - 2) w_n^2 r, which gives k1 = w_n^2, k2 = 2 zeta w_n.

(b) Fixed-time LQ with the terminal constraint eps(T_f) = 0 (Laghrouche, Plestan & Glumineau 2007),
    in feedback form from any state: with H = [[A, -B B^T / r], [-Q, -A^T]] and
    Phi(tau) = expm(H tau) in 2x2 blocks, P(tau) = -Phi12(tau)^-1 Phi11(tau) and
    v0 = -(1/r) B^T P(T_f - t) eps. For Q = 0 the gains are [6/tau^2, 4/tau]. The table is
    precomputed for t_k = k/fs while T_f - t_k >= tau_min; after that the LQR gains take over.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.linalg

from .._validation import real
from ..errors import ParameterError

__all__ = ["A_ERR", "B_ERR", "lqr_weights", "lqr_gains", "lqr_gains_from_weights", "fixed_time_gains",
           "fixed_time_gain_table"]

A_ERR = np.array([[0.0, 1.0], [0.0, 0.0]])
B_ERR = np.array([[0.0], [1.0]])
_ZETA_MIN = 1.0 / math.sqrt(2.0)


def _weights(Q) -> np.ndarray:
    Q = np.asarray(Q, dtype=float)
    if Q.shape == (2,):
        Q = np.diag(Q)
    if Q.shape != (2, 2) or not np.all(np.isfinite(Q)):
        raise ParameterError(f"Q must be a finite 2x2 matrix or the diagonal (q1, q2), got {np.asarray(Q)!r}")
    if not np.allclose(Q, Q.T) or np.min(np.linalg.eigvalsh(Q)) < -1e-12 * max(1.0, np.abs(Q).max()):
        raise ParameterError(f"Q must be symmetric positive semi-definite, got {Q.tolist()!r}")
    return Q


def lqr_weights(f_n: float, zeta: float = _ZETA_MIN, *, r: float = 1.0) -> tuple[np.ndarray, float]:
    """(Q, r) of the LQR whose closed loop p^2 + k2 p + k1 has natural frequency f_n [Hz], damping zeta"""
    f_n = real("f_n", f_n, positive=True)
    zeta = real("zeta", zeta)
    if zeta < _ZETA_MIN - 1e-12:
        raise ParameterError(f"zeta must be >= 1/sqrt(2) = 0.7071 for an LQR (q2 >= 0), got {zeta!r}")
    r = real("r", r, positive=True)
    wn = 2 * math.pi * f_n
    return np.diag([wn**4 * r, max(0.0, 4 * zeta**2 - 2) * wn**2 * r]), r


def lqr_gains_from_weights(Q, r: float = 1.0) -> np.ndarray:
    """K_n = [k1, k2] = r^-1 B^T P from the algebraic Riccati equation (scipy ``solve_continuous_are``)"""
    Q = _weights(Q)
    r = real("r", r, positive=True)
    if Q[0, 0] <= 0:
        raise ParameterError(f"q1 = Q[0, 0] must be > 0 (otherwise e1 is not penalised), got {Q[0, 0]!r}")
    return np.array(_riccati_gains(Q.tobytes(), r))


@functools.lru_cache(maxsize=512)
def _riccati_gains(q: bytes, r: float) -> tuple:
    """r^-1 B^T P of the Riccati solution for the weights ``q`` (the bytes of the float 2x2 Q) and ``r``, as a
    tuple. Memoised on the exact inputs: a design search builds many gain sets with the same f_n and zeta,
    and the same inputs give the same numbers, so each distinct solve is done once per process."""
    Q = np.frombuffer(q, dtype=float).reshape(2, 2)
    P = scipy.linalg.solve_continuous_are(A_ERR, B_ERR, Q, np.array([[r]]))
    return tuple((B_ERR.T @ P / r).ravel().tolist())


def lqr_gains(f_n: float, zeta: float = _ZETA_MIN, *, r: float = 1.0) -> np.ndarray:
    """LQR gains [k1 (1/s^2), k2 (1/s)] for the closed-loop natural frequency f_n [Hz] and damping zeta

    ``r``: the control weight of the LQR cost (the state weights follow from f_n and zeta).
    """
    Q, r = lqr_weights(f_n, zeta, r=r)
    return lqr_gains_from_weights(Q, r)


def fixed_time_gains(tau: float, Q=None, r: float = 1.0) -> np.ndarray:
    """terminal-constrained LQ gains [k1(tau), k2(tau)] at time-to-go ``tau`` [s] (Q = None: Q = 0)"""
    tau = real("tau", tau, positive=True)
    return fixed_time_gain_table_tau(np.array([tau]), Q, r)[0]


def fixed_time_gain_table_tau(taus, Q=None, r: float = 1.0) -> np.ndarray:
    """gains [k1, k2] (rows) for each time-to-go in ``taus`` [s] via the Hamiltonian matrix exponential"""
    Q = np.zeros((2, 2)) if Q is None else _weights(Q)
    r = real("r", r, positive=True)
    taus = np.asarray(taus, dtype=float)
    if taus.ndim != 1 or np.any(~np.isfinite(taus)) or np.any(taus <= 0):
        raise ParameterError("time-to-go values must be a 1-D array of finite values > 0 s")
    H = np.block([[A_ERR, -B_ERR @ B_ERR.T / r], [-Q, -A_ERR.T]])
    out = np.empty((taus.size, 2))
    for i, tau in enumerate(taus):
        Phi = scipy.linalg.expm(H * tau)
        P = -np.linalg.solve(Phi[:2, 2:], Phi[:2, :2])
        out[i] = (B_ERR.T @ P).ravel() / r
    return out


def fixed_time_gain_table(*, fs: float, T_f: float, tau_min: float, Q=None, r: float = 1.0) -> np.ndarray:
    """gain table (n, 2) for the samples t_k = k/fs, k = 0 .. n-1, with T_f - t_k >= tau_min.

    Row k holds [k1, k2] of :func:`fixed_time_gains` at time-to-go tau = T_f - k/fs; from sample n on
    the controller uses its LQR gains. ``Q`` (2x2 or its diagonal) and ``r`` are the LQ weights
    (Q = None: pure terminal constraint, gains [6/tau^2, 4/tau]).
    """
    fs = real("fs", fs, positive=True)
    T_f = real("T_f", T_f, positive=True)
    tau_min = real("tau_min", tau_min, positive=True)
    if tau_min >= T_f:
        raise ParameterError(f"tau_min must be < T_f, got tau_min={tau_min!r} s, T_f={T_f!r} s")
    n = int(math.floor((T_f - tau_min) * fs * (1 + 1e-12))) + 1
    if n > 1_000_000:
        raise ParameterError(f"the gain table would hold {n} samples; T_f={T_f} s at fs={fs} Hz is too long")
    taus = T_f - np.arange(n) / fs
    return fixed_time_gain_table_tau(taus, Q, r)
