"""Frozen parameter objects of the stage model, seed Eqs. (1)-(6), in SI units.

Eq. (6) (METHOD §1.3), with c = b + beta1*sigma0 + beta2 and g_u = T*k_am::

    m x'' = g_u u - c x' - k x - Psi(x) - beta0 z + beta1 sigma1 |x'| z + d
    z'    = sigma0 x' - sigma1 |x'| z
    Psi(x) = psi1 x + psi3 x^3 + psi5 x^5

The seed prints Eq. (1) with ``m x'`` (read ``m x''``) and Eq. (5) with misplaced absolute-value
bars (read ``-beta1 sigma1 |x'| z``); both corrections are applied here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .._validation import real
from ..errors import ParameterError

__all__ = ["StageParams", "PARAM_UNITS", "N_STAGE_P", "pack_stage"]

#: units of every field, for reports, JSON files and the CLI
PARAM_UNITS: dict[str, str] = {
    "m": "kg",
    "b": "N*s/m",
    "k": "N/m",
    "T": "N/V",
    "k_am": "V/V",
    "psi1": "N/m",
    "psi3": "N/m^3",
    "psi5": "N/m^5",
    "sigma0": "-",
    "sigma1": "1/m",
    "beta0": "N/m",
    "beta1": "N*s/m",
    "beta2": "N*s/m",
    "u_min": "V",
    "u_max": "V",
}


@dataclass(frozen=True, slots=True, kw_only=True)
class StageParams:
    """Parameters of one axis of the hysteresis-friction stage model (seed Eqs. (1)-(6)).

    Defaults are the nominal set of METHOD §1.5 (one axis of the paper's stage).
    """

    m: float = 0.15
    """effective moving mass [kg]"""
    b: float = 40.0
    """structural damping [N*s/m]"""
    k: float = 5.5e6
    """linear stiffness [N/m]"""
    T: float = 3.425
    """electromechanical transformer ratio, platform force per piezo volt [N/V]"""
    k_am: float = 20.0
    """driver amplification, piezo volt per DAC volt [V/V]"""
    psi: tuple[float, float, float] = (0.0, 4.7e13, 0.0)
    """odd stiffness polynomial coefficients (psi1 [N/m], psi3 [N/m^3], psi5 [N/m^5])"""
    sigma0: float = 1.0
    """z-dynamics gain on velocity [-] (z in metres)"""
    sigma1: float = 5.0e4
    """z-dynamics saturation rate [1/m]"""
    beta0: float = 2.0e6
    """bristle stiffness [N/m]"""
    beta1: float = 5.0
    """bristle damping [N*s/m]"""
    beta2: float = 10.0
    """viscous damping coefficient [N*s/m]"""
    u_min: float = 0.0
    """lowest DAC voltage [V]"""
    u_max: float = 7.5
    """highest DAC voltage [V]"""

    def __post_init__(self):
        for name in ("m", "k", "T", "k_am", "sigma0"):
            object.__setattr__(self, name, real(name, getattr(self, name), positive=True))
        for name in ("b", "sigma1", "beta0", "beta1", "beta2"):
            object.__setattr__(self, name, real(name, getattr(self, name), nonnegative=True))
        try:
            psi = tuple(float(v) for v in self.psi)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"psi must be a sequence of 3 numbers [psi1, psi3, psi5], got {self.psi!r}") from exc
        if len(psi) != 3:
            raise ParameterError(f"psi must have 3 coefficients [psi1, psi3, psi5], got {len(psi)}: {self.psi!r}")
        for i, v in zip((1, 3, 5), psi):
            real(f"psi{i}", v)
        object.__setattr__(self, "psi", psi)
        u_min = real("u_min", self.u_min)
        u_max = real("u_max", self.u_max)
        if not u_max > u_min:
            raise ParameterError(f"u_max must be > u_min, got u_min={u_min!r}, u_max={u_max!r}")
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)

    # -- derived quantities -------------------------------------------------------------------
    @property
    def g_u(self) -> float:
        """force per DAC volt, T*k_am [N/V]"""
        return self.T * self.k_am

    @property
    def c(self) -> float:
        """total linear damping b + beta1*sigma0 + beta2 [N*s/m]"""
        return self.b + self.beta1 * self.sigma0 + self.beta2

    @property
    def z_sat(self) -> float:
        """saturation level of the friction state sigma0/sigma1 [m] (inf when sigma1 = 0)"""
        return self.sigma0 / self.sigma1 if self.sigma1 > 0 else math.inf

    def Psi(self, x):
        """odd stiffness polynomial Psi(x) [N] for x [m]"""
        p1, p3, p5 = self.psi
        x = np.asarray(x, dtype=float)
        x2 = x * x
        return x * (p1 + x2 * (p3 + x2 * p5))

    def resonances_hz(self) -> dict[str, float]:
        """first resonance in Hz: saturated z (sqrt(k/m)), small signal about z = 0 and just after a
        reversal from saturation (METHOD §1.3 P3), all at x = 0."""
        w = lambda kk: math.sqrt(kk / self.m) / (2 * math.pi)  # noqa: E731
        b0s0 = self.beta0 * self.sigma0
        return {"saturated": w(self.k), "small_signal": w(self.k + b0s0), "after_reversal": w(self.k + 2 * b0s0)}

    def invariants(self) -> dict[str, float]:
        """the mass-normalised combinations that voltage/displacement data identify (issue #3)"""
        return {
            "k/m": self.k / self.m,
            "c/m": self.c / self.m,
            "g_u/m": self.g_u / self.m,
            "psi3/m": self.psi[1] / self.m,
            "beta0*sigma0/m": self.beta0 * self.sigma0 / self.m,
            "beta1*sigma0/m": self.beta1 * self.sigma0 / self.m,
            "sigma1": self.sigma1,
        }

    def replace(self, **changes) -> "StageParams":
        """a copy with some fields changed (validated again)"""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """flat dict of the fields in SI units, psi expanded to psi1, psi3, psi5"""
        out = {}
        for f in dataclasses.fields(self):
            if f.name == "psi":
                out["psi1"], out["psi3"], out["psi5"] = self.psi
            else:
                out[f.name] = getattr(self, f.name)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "StageParams":
        """inverse of :meth:`to_dict`; also accepts ``psi`` as a list; unknown keys are an error

        ``d``: the dict of :meth:`to_dict` (SI units).
        """
        d = dict(d)
        if "psi" not in d:
            d["psi"] = (d.pop("psi1", 0.0), d.pop("psi3", 0.0), d.pop("psi5", 0.0))
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ParameterError(f"unknown stage parameter(s) {unknown}; expected {sorted(names - {'psi'}) + ['psi1', 'psi3', 'psi5']}")
        return cls(**d)


# ------------------------------------------------------------------------------------------------
# packed layout for the compiled kernels (one row per axis)
# ------------------------------------------------------------------------------------------------
#: index of each stage parameter in the packed row
IDX = dict(m=0, c=1, k=2, g_u=3, psi1=4, psi3=5, psi5=6, sigma0=7, sigma1=8, beta0=9, beta1=10, u_min=11, u_max=12)
N_STAGE_P = 13


def stage_values(p: StageParams) -> tuple:
    """the Eq. (6) coefficients of ``p`` in the kernel row layout :data:`IDX` (a tuple of N_STAGE_P floats)"""
    psi1, psi3, psi5 = p.psi
    return (p.m, p.c, p.k, p.g_u, psi1, psi3, psi5, p.sigma0, p.sigma1, p.beta0, p.beta1, p.u_min, p.u_max)


def pack_stage(p: StageParams) -> np.ndarray:
    """pack the Eq. (6) coefficients of ``p`` into the kernel row layout :data:`IDX`"""
    return np.array(stage_values(p), dtype=float)
