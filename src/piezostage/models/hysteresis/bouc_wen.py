"""Bouc-Wen hysteresis: the z-operator driven by its input path, and the benchmark oscillator.

General form of the Noel-Schoukens benchmark (SOURCE.md of ``shared/data/boucwen``):

    m_L y'' + c_L y' + k_L y + z = u
    z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)

Dividing the second equation by y' gives the rate-independent operator y -> z,

    dz/dy = alpha - beta (gamma sign(dy) |z|^(nu-1) z + delta |z|^nu),

which :class:`BoucWen` integrates along each straight increment of y: exactly for nu = 1 (the ODE
is linear in z on each monotone stretch and each sign of z), with RK4 substeps otherwise.
:func:`simulate_oscillator` integrates the full oscillator in time with RK4 at ``fs*upsample``.

Units: y [m], z and u [N], alpha [N/m], beta [N^(1-nu)/m] (1/m for nu = 1), gamma, delta, nu [-],
m_L [kg], c_L [N*s/m], k_L [N/m], fs [Hz].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..._validation import finite_array, integer, real
from ...errors import ParameterError, SimulationError
from . import _kernels as K
from .base import HysteresisModel

__all__ = ["BoucWenParams", "BoucWen", "BoucWenOscillatorParams", "simulate_oscillator",
           "simulate_oscillator_states"]


def _bw_checks(obj) -> None:
    object.__setattr__(obj, "alpha", real("alpha", obj.alpha, positive=True))
    object.__setattr__(obj, "beta", real("beta", obj.beta, nonnegative=True))
    object.__setattr__(obj, "gamma", real("gamma", obj.gamma))
    object.__setattr__(obj, "delta", real("delta", obj.delta))
    object.__setattr__(obj, "nu", real("nu", obj.nu, low=1.0))


@dataclass(frozen=True, slots=True, kw_only=True)
class BoucWenParams:
    """Parameters of the Bouc-Wen z-model; defaults are the benchmark's true values (Table 1)."""

    alpha: float = 5.0e4
    """initial slope dz/dy at z = 0 [N/m] (> 0)"""
    beta: float = 1.0e3
    """nonlinearity scale [N^(1-nu)/m], i.e. [1/m] for nu = 1"""
    gamma: float = 0.8
    """weight of the direction-dependent term gamma sign(dy) |z|^(nu-1) z [-]"""
    delta: float = -1.1
    """weight of the symmetric term delta |z|^nu [-]"""
    nu: float = 1.0
    """exponent, >= 1 (below 1 the right side is not Lipschitz at z = 0) [-]"""

    def __post_init__(self):
        _bw_checks(self)


@dataclass(frozen=True, slots=True, kw_only=True)
class BoucWen(HysteresisModel):
    """Rate-independent Bouc-Wen operator y [m] -> z [N].

    State layout: ``[y_prev [m], z [N]]``. For nu = 1 every straight increment is integrated in
    closed form (exponential solution per sign of z, the zero crossing located exactly); for other
    nu with classical RK4 in |dy| with at least ``substeps`` steps per increment (more when the
    local rate requires it).

    >>> bw = BoucWen()
    >>> z = bw.simulate([1e-4, 0.0])
    >>> round(float(z[0]), 4)    # loading: z = alpha (exp(b*dy) - 1)/b, b = -beta*(gamma+delta) = 300 1/m
    5.0758
    """

    input_unit = "m"
    output_unit = "N"

    params: BoucWenParams = field(default_factory=BoucWenParams, kw_only=False)
    """z-model parameters"""
    y0: float = 0.0
    """initial input, the reference point of the first increment [m]"""
    z0: float = 0.0
    """initial hysteretic force [N]"""
    substeps: int = 4
    """minimum RK4 steps per increment when nu != 1 [-]"""

    def __post_init__(self):
        if not isinstance(self.params, BoucWenParams):
            raise TypeError(f"params must be a BoucWenParams, got {type(self.params).__name__}")
        object.__setattr__(self, "y0", real("y0", self.y0))
        object.__setattr__(self, "z0", real("z0", self.z0))
        object.__setattr__(self, "substeps", integer("substeps", self.substeps, low=1))

    def init_state(self) -> np.ndarray:
        """``[y0 [m], z0 [N]]``"""
        return np.array([self.y0, self.z0])

    def _increment(self, z: float, dy: float) -> float:
        p = self.params
        if p.nu == 1.0:
            return K.bw_increment_nu1(z, dy, p.alpha, p.beta, p.gamma, p.delta)
        return K.bw_increment_rk4(z, dy, p.alpha, p.beta, p.gamma, p.delta, p.nu, self.substeps)

    def step(self, state, w) -> tuple[float, np.ndarray]:
        """update along the straight increment from ``state[0]`` to ``w`` [m]; returns (z [N],
        new state ``[w, z]``)"""
        st = self._state(state, 2)
        w = self._sample(w)
        z = self._increment(st[1], w - st[0])
        if not math.isfinite(z):
            raise SimulationError("BoucWen.step: z became non-finite")
        return z, np.array([w, z])

    def simulate(self, w, *, state=None) -> np.ndarray:
        """z [N] after each sample of the path ``w`` [m] (compiled loop)"""
        y = self._path(w)
        st = self._state(state, 2)
        p = self.params
        z_out = np.empty_like(y)
        status = K.bw_simulate(y, st[0], st[1], p.alpha, p.beta, p.gamma, p.delta, p.nu,
                               self.substeps, z_out)
        self._raise_status(status)
        return z_out


@dataclass(frozen=True, slots=True, kw_only=True)
class BoucWenOscillatorParams:
    """The single-DOF Bouc-Wen oscillator of the benchmark; defaults are its true values (Table 1).

    m_L y'' + c_L y' + k_L y + z = u,  z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)
    """

    m_L: float = 2.0
    """mass [kg]"""
    c_L: float = 10.0
    """viscous damping [N*s/m]"""
    k_L: float = 5.0e4
    """linear stiffness [N/m]"""
    alpha: float = 5.0e4
    """Bouc-Wen initial stiffness dz/dy at z = 0 [N/m]"""
    beta: float = 1.0e3
    """Bouc-Wen nonlinearity scale [N^(1-nu)/m] ([1/m] for nu = 1)"""
    gamma: float = 0.8
    """Bouc-Wen direction-dependent weight [-]"""
    delta: float = -1.1
    """Bouc-Wen symmetric weight [-]"""
    nu: float = 1.0
    """Bouc-Wen exponent, >= 1 [-]"""

    def __post_init__(self):
        object.__setattr__(self, "m_L", real("m_L", self.m_L, positive=True))
        object.__setattr__(self, "c_L", real("c_L", self.c_L, nonnegative=True))
        object.__setattr__(self, "k_L", real("k_L", self.k_L))
        _bw_checks(self)

    @property
    def hysteresis(self) -> BoucWenParams:
        """the z-model part as :class:`BoucWenParams`"""
        return BoucWenParams(alpha=self.alpha, beta=self.beta, gamma=self.gamma, delta=self.delta, nu=self.nu)

    @property
    def natural_frequency_hz(self) -> float:
        """linear natural frequency sqrt((k_L + alpha)/m_L)/(2 pi) [Hz] (35.59 Hz for the benchmark)"""
        return math.sqrt((self.k_L + self.alpha) / self.m_L) / (2.0 * math.pi)

    def pack(self) -> np.ndarray:
        """packed kernel row (m_L, c_L, k_L, alpha, beta, gamma, delta, nu), SI units"""
        return np.array([self.m_L, self.c_L, self.k_L, self.alpha, self.beta, self.gamma, self.delta, self.nu])


def _half_step_input(u: np.ndarray, factor: int, periodic: bool) -> np.ndarray:
    """the force ``u`` [N] (len n, at fs) interpolated to the grid t = j/(fs*factor), j = 0..factor*(n-1).

    ``periodic``: band-limited (zero-padded FFT) interpolation of one period of a periodic signal.
    Otherwise a not-a-knot cubic spline through the samples.
    """
    n = u.shape[0]
    m = n * factor
    if periodic:
        from scipy import fft as sfft

        spec = sfft.rfft(u)
        padded = np.zeros(m // 2 + 1, dtype=complex)
        padded[: spec.shape[0]] = spec
        if n % 2 == 0:
            padded[n // 2] *= 0.5   # split the Nyquist line between +/- fs/2
        fine = sfft.irfft(padded, n=m) * (m / n)
        return fine[: factor * (n - 1) + 1]
    if n < 4:
        raise ParameterError(f"u needs at least 4 samples for cubic interpolation, got {n}")
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(np.arange(n, dtype=float), u, bc_type="not-a-knot")
    return spline(np.arange(factor * (n - 1) + 1) / factor)


def simulate_oscillator_states(params: BoucWenOscillatorParams, u, fs, *, upsample: int = 20,
                               x0=None, periodic: bool = False) -> np.ndarray:
    """State (y [m], y' [m/s], z [N]) of the Bouc-Wen oscillator at the input sample instants.

    Parameters
    ----------
    params : BoucWenOscillatorParams
        oscillator parameters (SI units).
    u : array (n,)
        force input [N] sampled at ``fs``; u[k] is the force at t_k = k/fs.
    fs : float
        sampling rate of ``u`` and of the output [Hz].
    upsample : int
        RK4 steps per input sample (the benchmark integrates at 20*750 Hz = 15 kHz).
    x0 : array (3,) or None
        initial state (y [m], y' [m/s], z [N]) at t_0; default zeros.
    periodic : bool
        ``u`` holds whole periods of a periodic input: interpolate it band-limited (FFT).
        Otherwise a cubic spline interpolates between samples.

    Returns
    -------
    array (n, 3): the state at t_k = k/fs; row 0 is ``x0``.
    """
    if not isinstance(params, BoucWenOscillatorParams):
        raise TypeError(f"params must be a BoucWenOscillatorParams, got {type(params).__name__}")
    u = np.ascontiguousarray(finite_array("u", u, ndim=1))
    if u.shape[0] < 2:
        raise ParameterError(f"u must have at least 2 samples, got {u.shape[0]}")
    fs = real("fs", fs, positive=True)
    upsample = integer("upsample", upsample, low=1)
    if not isinstance(periodic, (bool, np.bool_)):
        raise ParameterError(f"periodic must be a bool, got {periodic!r} ({type(periodic).__name__})")
    if x0 is None:
        x0 = np.zeros(3)
    else:
        x0 = np.ascontiguousarray(finite_array("x0", x0, ndim=1))
        if x0.shape != (3,):
            raise ParameterError(f"x0 must have shape (3,) = (y [m], y' [m/s], z [N]), got {x0.shape}")
    u_half = _half_step_input(u, 2 * upsample, bool(periodic))
    out = np.empty((u.shape[0], 3))
    status = K.bw_oscillator(params.pack(), u_half, 1.0 / (fs * upsample), upsample, x0, out)
    if status != K.OK:
        bad = int(np.flatnonzero(~np.isfinite(out[:, 0]))[0])
        raise SimulationError(f"simulate_oscillator: the state became non-finite at sample {bad} "
                              f"(t = {bad / fs:.6g} s); reduce the input or increase upsample")
    return out


def simulate_oscillator(params: BoucWenOscillatorParams, u, fs, *, upsample: int = 20, x0=None,
                        periodic: bool = False) -> np.ndarray:
    """Displacement y [m] of the Bouc-Wen oscillator driven by the force ``u`` [N] sampled at ``fs`` [Hz].

    Classical RK4 at ``fs*upsample`` (compiled); the input between samples is band-limited (FFT)
    interpolated when ``periodic`` (``u`` holds whole periods), cubic-spline interpolated otherwise.
    ``x0`` = (y [m], y' [m/s], z [N]) at t_0 (default zeros). See :func:`simulate_oscillator_states`.

    >>> p = BoucWenOscillatorParams()
    >>> round(p.natural_frequency_hz, 2)
    35.59
    >>> t = np.arange(7500) / 750.0
    >>> y = simulate_oscillator(p, 1.0 * np.sin(2 * np.pi * 1.0 * t), 750.0)   # 1 N at 1 Hz
    >>> round(float(y.max()) * 1e6, 2)     # quasi-static, small signal: about 1 N / (k_L + alpha) [um]
    10.15

    ``params``: the oscillator's :class:`BoucWenOscillatorParams`.
    """
    return simulate_oscillator_states(params, u, fs, upsample=upsample, x0=x0, periodic=periodic)[:, 0]
