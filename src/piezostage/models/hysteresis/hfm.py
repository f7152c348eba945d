"""The paper's hysteresis-friction z-model (seed Eq. (3), METHOD §1.3) as a rate-independent operator.

    z' = sigma0 x' - sigma1 |x'| z        <=>        dz = sigma0 dx - sigma1 |dx| z

Dividing by |x'| removes time: z is a function of the *path* of x only (P2). Along a monotone
stretch from the point (x_r, z_r), with s = sign(x - x_r),

    z(x) = s sigma0/sigma1 + (z_r - s sigma0/sigma1) exp(-sigma1 |x - x_r|),

which :class:`HysteresisFriction` uses to step exactly along every straight increment of x. The
output is the static hysteresis force beta0*z [N] of Eq. (2); the damping terms beta1 z' and
beta2 x' of Eq. (2) are rate-dependent and belong to the plant dynamics, not to this operator.
Boundedness (P1): |z| <= max(|z(0)|, sigma0/sigma1) for every input path.

Units: x [m], z [m], sigma0 [-], sigma1 [1/m], beta0 [N/m], output force [N].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..._validation import real
from ..params import StageParams
from . import _kernels as K
from .base import HysteresisModel

__all__ = ["HFMParams", "HysteresisFriction", "z_closed_form"]


@dataclass(frozen=True, slots=True, kw_only=True)
class HFMParams:
    """Parameters of the hysteresis-friction z-model, Eq. (3), and its force beta0*z.

    Defaults are the nominal set of METHOD §1.5 (z_sat = sigma0/sigma1 = 20 um).
    """

    sigma0: float = 1.0
    """z-dynamics gain on the increment of x [-] (z in metres)"""
    sigma1: float = 5.0e4
    """saturation rate of z per metre travelled [1/m] (0 = no saturation: z = z0 + sigma0*(x - x0))"""
    beta0: float = 2.0e6
    """bristle stiffness, force per metre of z [N/m]"""

    def __post_init__(self):
        object.__setattr__(self, "sigma0", real("sigma0", self.sigma0, positive=True))
        object.__setattr__(self, "sigma1", real("sigma1", self.sigma1, nonnegative=True))
        object.__setattr__(self, "beta0", real("beta0", self.beta0, nonnegative=True))

    @property
    def z_sat(self) -> float:
        """saturation level sigma0/sigma1 of z [m] (inf when sigma1 = 0)"""
        return self.sigma0 / self.sigma1 if self.sigma1 > 0 else math.inf

    @property
    def force_bound(self) -> float:
        """largest hysteresis force beta0*sigma0/sigma1 reached from inside the band [N]"""
        return self.beta0 * self.z_sat

    @classmethod
    def from_stage(cls, params: StageParams) -> "HFMParams":
        """the sigma0, sigma1, beta0 of a :class:`~piezostage.models.StageParams`

        ``params``: the axis's :class:`~piezostage.models.StageParams`.
        """
        if not isinstance(params, StageParams):
            raise TypeError(f"params must be a StageParams, got {type(params).__name__}")
        return cls(sigma0=params.sigma0, sigma1=params.sigma1, beta0=params.beta0)


def z_closed_form(x, *, x_r: float, z_r: float, sigma0: float, sigma1: float) -> np.ndarray:
    """z [m] at the positions ``x`` [m] reached *monotonically* from the point (``x_r`` [m], ``z_r`` [m]).

    Implements METHOD §1.3 P2: z = s sigma0/sigma1 + (z_r - s sigma0/sigma1) exp(-sigma1 |x - x_r|)
    with s = sign(x - x_r) (for sigma1 = 0: z = z_r + sigma0 (x - x_r)). Each entry of ``x`` is
    treated as the end of its own monotone stretch from x_r. ``sigma0`` [-], ``sigma1`` [1/m].

    >>> float(z_closed_form(1e-3, x_r=0.0, z_r=0.0, sigma0=1.0, sigma1=5e4))  # saturated: sigma0/sigma1
    2e-05
    """
    sigma0 = real("sigma0", sigma0, positive=True)
    sigma1 = real("sigma1", sigma1, nonnegative=True)
    x_r = real("x_r", x_r)
    z_r = real("z_r", z_r)
    dx = np.asarray(x, dtype=np.float64) - x_r
    s = np.sign(dx)
    if sigma1 == 0.0:
        return z_r + sigma0 * dx
    zs = sigma0 / sigma1
    with np.errstate(under="ignore"):
        return s * zs + (z_r - s * zs) * np.exp(-sigma1 * np.abs(dx))


@dataclass(frozen=True, slots=True, kw_only=True)
class HysteresisFriction(HysteresisModel):
    """Rate-independent hysteresis-friction operator x [m] -> F = beta0*z [N] (Eq. (3), P2 exact).

    State layout: ``[x_prev [m], z [m]]``, the last input sample and the friction state.

    >>> hf = HysteresisFriction()
    >>> f = hf.simulate([0.0, 1e-3, 0.0])   # up to saturation, then back down to saturation
    >>> np.round(f, 6).tolist()
    [0.0, 40.0, -40.0]
    """

    input_unit = "m"
    output_unit = "N"

    params: HFMParams = field(default_factory=HFMParams, kw_only=False)
    """z-model parameters sigma0 [-], sigma1 [1/m], beta0 [N/m]"""
    x0: float = 0.0
    """initial position, the reference point of the first increment [m]"""
    z0: float = 0.0
    """initial friction state [m]"""

    def __post_init__(self):
        if not isinstance(self.params, HFMParams):
            raise TypeError(f"params must be an HFMParams, got {type(self.params).__name__}")
        object.__setattr__(self, "x0", real("x0", self.x0))
        object.__setattr__(self, "z0", real("z0", self.z0))

    @classmethod
    def from_stage(cls, params: StageParams, *, x0: float = 0.0, z0: float = 0.0) -> "HysteresisFriction":
        """the operator of a stage axis (its sigma0, sigma1, beta0), from ``x0`` [m], ``z0`` [m]

        ``params``: the axis's :class:`~piezostage.models.StageParams`.
        """
        return cls(HFMParams.from_stage(params), x0=x0, z0=z0)

    def init_state(self) -> np.ndarray:
        """``[x0 [m], z0 [m]]``"""
        return np.array([self.x0, self.z0])

    def step(self, state, w) -> tuple[float, np.ndarray]:
        """exact update along the straight increment from ``state[0]`` to ``w`` [m]; returns
        (force beta0*z [N], new state ``[w, z]``)"""
        st = self._state(state, 2)
        w = self._sample(w)
        p = self.params
        z = K.hfm_increment(st[1], w - st[0], p.sigma0, p.sigma1)
        return p.beta0 * z, np.array([w, z])

    def simulate_z(self, w, *, state=None) -> np.ndarray:
        """friction state z [m] after each sample of the path ``w`` [m] (compiled loop)"""
        x = self._path(w)
        st = self._state(state, 2)
        p = self.params
        z_out = np.empty_like(x)
        status = K.hfm_simulate(x, st[0], st[1], p.sigma0, p.sigma1, z_out)
        self._raise_status(status)
        return z_out

    def simulate(self, w, *, state=None) -> np.ndarray:
        """hysteresis force beta0*z [N] after each sample of the path ``w`` [m] (compiled loop)"""
        return self.params.beta0 * self.simulate_z(w, state=state)
