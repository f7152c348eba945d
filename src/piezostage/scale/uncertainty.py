"""The frozen description of parameter uncertainty and the reproducible draw of true plants.

A :class:`Uncertainty` maps :class:`~piezostage.StageParams` fields to a :class:`Spread`: a
relative deviation from the nominal value, drawn from a normal distribution (``spread`` = relative
standard deviation) truncated at ``truncation`` standard deviations, or from a uniform one
(``spread`` = relative half-width). The true value of field f in draw b is::

    f_b = f_nominal * (1 + spread_f * z_fb)

and ``z_fb`` comes from its own generator seeded with ``(seed, b, code of f)``: the plant of draw b
depends only on ``(seed, b)`` and the spec of field f, never on the number of draws, on how they
are chunked, on the backend or on which other fields are uncertain. A relative deviation never
flips the sign of a parameter or drives it to zero: the factor ``1 + spread z`` is kept at or
above :data:`MIN_FACTOR` (the normal distribution is truncated there too), so every draw is a
physical plant.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtr, ndtri

from .._validation import real
from ..errors import ParameterError
from ..models.params import PARAM_UNITS, StageParams

__all__ = ["Spread", "Uncertainty", "UNCERTAIN_FIELDS", "DISTRIBUTIONS", "MIN_FACTOR", "MAX_SPREAD",
           "column_name"]

#: fields a spread may be given for, in their fixed order (the order also fixes each field's stream code)
UNCERTAIN_FIELDS = ("m", "b", "k", "T", "k_am", "psi1", "psi3", "psi5", "sigma0", "sigma1", "beta0", "beta1",
                    "beta2")
DISTRIBUTIONS = ("normal", "uniform")
#: lowest relative factor 1 + spread*z of a draw: a deviation never flips a sign or reaches zero
MIN_FACTOR = 0.1
#: largest accepted relative spread (a spread of 10 is almost always "10 %" typed as 10)
MAX_SPREAD = 2.0
#: offset of the field code in the draw's seed, so that parameter streams never collide with the
#: simulator's noise streams seeded with (seed, b)
_STREAM_BASE = 1_000_003

_UNIT_WORDS = {"kg": "kg", "N*s/m": "Ns_per_m", "N/m": "N_per_m", "N/V": "N_per_V", "V/V": "V_per_V",
               "N/m^3": "N_per_m3", "N/m^5": "N_per_m5", "-": "nondim", "1/m": "per_m", "V": "V"}


def column_name(name: str) -> str:
    """the CSV column of a StageParams field, with its SI unit (e.g. ``m_kg``, ``k_N_per_m``)"""
    return f"{name}_{_UNIT_WORDS[PARAM_UNITS[name]]}"


@dataclass(frozen=True, slots=True, kw_only=True)
class Spread:
    """Uncertainty of one parameter, relative to its nominal value."""

    spread: float
    """relative standard deviation (normal) or relative half-width (uniform) [-]; 0.1 = 10 %"""
    distribution: str = "normal"
    """"normal" (truncated, see :class:`Uncertainty`) or "uniform\""""

    def __post_init__(self):
        if self.distribution not in DISTRIBUTIONS:
            raise ParameterError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}; got {self.distribution!r}")
        s = real("spread", self.spread, nonnegative=True, high=MAX_SPREAD)
        if self.distribution == "uniform" and s > 1 - MIN_FACTOR:
            raise ParameterError(f"a uniform spread is the relative half-width and must be <= {1 - MIN_FACTOR:g} so "
                                 f"that the parameter stays physical (factor >= {MIN_FACTOR:g}), got {s:g}")
        object.__setattr__(self, "spread", s)


def _as_spread(name: str, value) -> Spread:
    if isinstance(value, Spread):
        return value
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = (value,)
    if isinstance(value, (tuple, list)) and 1 <= len(value) <= 2:
        try:
            return Spread(spread=value[0], distribution=value[1] if len(value) == 2 else "normal")
        except ParameterError as exc:
            raise ParameterError(f"uncertainty of {name!r}: {exc}") from None
    raise ParameterError(f"uncertainty of {name!r} must be a relative spread (e.g. 0.1), a (spread, distribution) "
                         f"pair or a Spread, got {value!r}")


@dataclass(frozen=True, slots=True)
class Uncertainty:
    """Relative uncertainty of :class:`~piezostage.StageParams` fields (see the module docstring).

    ``spreads`` maps field names (``m``, ``b``, ``k``, ``T``, ``k_am``, ``psi1``, ``psi3``, ``psi5``,
    ``sigma0``, ``sigma1``, ``beta0``, ``beta1``, ``beta2``) to a relative spread (a number: normal),
    a ``(spread, "normal" | "uniform")`` pair or a :class:`Spread`; ``truncation`` [standard
    deviations] bounds the normal draws. The voltage limits ``u_min``/``u_max`` are the DAC range,
    known exactly, and cannot be uncertain.

    >>> u = Uncertainty({"m": 0.1, "k": (0.05, "uniform")})
    >>> u.fields
    ('m', 'k')
    >>> Uncertainty.parse("m=0.1,k=0.05:uniform") == u
    True
    """

    spreads: dict = field(default_factory=dict)
    truncation: float = 3.0

    def __post_init__(self):
        if not isinstance(self.spreads, dict):
            raise ParameterError(f"spreads must be a dict of field name -> spread, got {type(self.spreads).__name__}")
        out = {}
        for name in self.spreads:
            if name in ("u_min", "u_max"):
                raise ParameterError(f"{name} is a DAC voltage limit, known exactly; it cannot be given a spread")
            if name == "psi":
                raise ParameterError("give the stiffness polynomial's spreads per coefficient: psi1, psi3, psi5")
            if name not in UNCERTAIN_FIELDS:
                raise ParameterError(f"unknown uncertain parameter {name!r}; expected one of {', '.join(UNCERTAIN_FIELDS)}")
        for name in UNCERTAIN_FIELDS:  # canonical order, so that equal specs compare and serialise equal
            if name in self.spreads:
                out[name] = _as_spread(name, self.spreads[name])
        object.__setattr__(self, "spreads", out)
        object.__setattr__(self, "truncation", real("truncation", self.truncation, low=0.5, high=10.0))

    def __hash__(self):
        return hash((tuple(self.spreads.items()), self.truncation))

    @property
    def fields(self) -> tuple[str, ...]:
        """the uncertain fields, in canonical order"""
        return tuple(self.spreads)

    @classmethod
    def parse(cls, text: str, *, truncation: float = 3.0) -> Uncertainty:
        """from the CLI spelling ``m=0.1,k=0.05:uniform,psi3=0.2`` (relative spreads; ``:uniform`` or
        ``:normal`` picks the distribution, normal by default)

        ``text``: the spelling; ``truncation``: normal draws are truncated at this many sigmas.
        """
        if not isinstance(text, str):
            raise ParameterError(f"spread must be text like 'm=0.1,k=0.1', got {type(text).__name__}")
        spreads = {}
        for item in (s.strip() for s in text.split(",")):
            if not item:
                continue
            name, eq, rest = item.partition("=")
            name = name.strip()
            value, _, dist = rest.partition(":")
            try:
                v = float(value)
            except ValueError:
                v = None
            if not eq or not name or v is None:
                raise ParameterError(f"spread item {item!r} must read NAME=VALUE[:normal|:uniform], e.g. m=0.1 or "
                                     f"k=0.05:uniform")
            if name in spreads:
                raise ParameterError(f"spread gives {name!r} twice")
            spreads[name] = (v, dist.strip().lower() or "normal")
        if not spreads:
            raise ParameterError(f"spread {text!r} names no parameter; e.g. m=0.1,k=0.1")
        return cls(spreads, truncation=truncation)

    def to_dict(self) -> dict:
        """JSON-ready: {"truncation": ..., "spreads": {name: {"spread": ..., "distribution": ...}}}"""
        return {"truncation": self.truncation,
                "spreads": {k: {"spread": v.spread, "distribution": v.distribution} for k, v in self.spreads.items()}}

    @classmethod
    def from_dict(cls, d: dict) -> Uncertainty:
        """the uncertainty of the dict ``d`` that :meth:`to_dict` wrote"""
        return cls({k: Spread(**v) for k, v in d["spreads"].items()}, truncation=d["truncation"])

    def check_nominal(self, nominal: StageParams) -> None:
        """refuse spreads on parameters whose nominal value is 0 (a relative spread leaves them at 0)"""
        if not isinstance(nominal, StageParams):
            raise ParameterError(f"nominal must be a StageParams, got {type(nominal).__name__}")
        values = nominal.to_dict()
        for name, sp in self.spreads.items():
            if sp.spread > 0 and values[name] == 0.0:
                raise ParameterError(f"{name} has the nominal value 0, so a relative spread of {sp.spread:g} leaves it at "
                                     f"0; drop it from the uncertainty or give a nonzero nominal value")

    def factors(self, seed: int, draw: int) -> dict[str, float]:
        """the relative factors 1 + spread*z of draw ``draw`` [-] (depend on (seed, draw) and the field's spec only)"""
        out = {}
        for name, sp in self.spreads.items():
            code = _STREAM_BASE + UNCERTAIN_FIELDS.index(name)
            q = float(np.random.default_rng([seed, draw, code]).random())
            out[name] = _factor(sp, q, self.truncation)
        return out

    def draw(self, nominal: StageParams, seed: int, draw: int) -> StageParams:
        """the true plant of draw ``draw``: ``nominal`` with every uncertain field scaled by its factor

        ``seed``: the study's seed; with ``draw`` it fixes the draw's random numbers.
        """
        values = nominal.to_dict()
        for name, f in self.factors(seed, draw).items():
            values[name] *= f
        return StageParams.from_dict(values)


def _factor(sp: Spread, q: float, truncation: float) -> float:
    """the factor of quantile ``q`` in [0, 1) of the spread's (truncated) distribution"""
    if sp.spread == 0.0:
        return 1.0
    if sp.distribution == "uniform":
        return 1.0 + sp.spread * (2.0 * q - 1.0)
    lo = max(-truncation, (MIN_FACTOR - 1.0) / sp.spread)
    hi = truncation
    plo, phi = float(ndtr(lo)), float(ndtr(hi))
    z = float(ndtri(plo + q * (phi - plo)))
    z = min(max(z, lo), hi)  # guard the last ulp of the inverse CDF
    return 1.0 + sp.spread * z if math.isfinite(z) else 1.0 + sp.spread * lo
