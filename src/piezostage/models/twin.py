"""The three-axis stage, its realism items (METHOD §6.5) and the paper's digital twin.

A :class:`Stage` holds the *nominal* parameters of the X, Y and Z axes (what a controller designer
knows), a :class:`Realism` description of everything the bare model of Eq. (1)-(6) leaves out, and
the 3x3 cross-coupling matrix. The plant that is simulated uses :meth:`Stage.true_params`, i.e. the
nominal values with the parameter mismatch of METHOD §6.4 applied when ``realism.mismatch`` is set.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .._validation import choice, integer, real
from ..errors import ParameterError
from .params import StageParams

__all__ = [
    "AXES",
    "Mismatch",
    "Realism",
    "Stage",
    "digital_twin",
    "REPORTED_IDENTIFICATION_SETS",
]

AXES = ("x", "y", "z")


@dataclass(frozen=True, slots=True, kw_only=True)
class Mismatch:
    """Relative deviation of the true plant from the nominal model (METHOD §6.4); 0.05 = +5 %.

    Each field is the relative error of the true plant's parameter of the same name: ``m`` mass,
    ``k`` stiffness, ``b`` damping, ``beta0`` and ``sigma1`` hysteresis, ``g_u`` voltage gain,
    ``psi3`` cubic stiffness.
    """

    m: float = 0.05
    k: float = -0.05
    b: float = 0.20
    beta0: float = -0.15
    sigma1: float = 0.10
    g_u: float = -0.03
    psi3: float = 0.20

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, real(f"mismatch.{f.name}", getattr(self, f.name), low=-0.9))

    def apply(self, p: StageParams) -> StageParams:
        """the true parameters: ``p`` with every relative deviation applied (g_u through T)"""
        psi = (p.psi[0], p.psi[1] * (1 + self.psi3), p.psi[2])
        return p.replace(m=p.m * (1 + self.m), k=p.k * (1 + self.k), b=p.b * (1 + self.b),
                         beta0=p.beta0 * (1 + self.beta0), sigma1=p.sigma1 * (1 + self.sigma1),
                         T=p.T * (1 + self.g_u), psi=psi)


@dataclass(frozen=True, slots=True, kw_only=True)
class Realism:
    """Everything the true plant has beyond Eq. (1)-(6) (METHOD §6.5). Zero switches an item off."""

    noise_rms: float = 2e-9
    """white sensor noise, RMS [m] (seeded)"""
    adc_bits: int = 16
    """ADC resolution [bit] over ``adc_range`` (0 = no quantisation)"""
    adc_range: float = 100e-6
    """ADC full scale [m]"""
    dac_bits: int = 16
    """DAC resolution [bit] over ``dac_range`` (0 = no quantisation)"""
    dac_range: float = 10.0
    """DAC full scale [V]"""
    delay_samples: int = 1
    """computation/IO delay: u_k is held on [t_{k+d}, t_{k+d+1}) [samples, 0-7]"""
    slew_rate: float = 0.0
    """DAC slew-rate limit [V/s] (0 = off; METHOD suggests 1e3 as an option)"""
    amp_bandwidth: float = 3e3
    """amplifier first-order low-pass corner [Hz] (0 = off)"""
    sensor_bandwidth: float = 10e3
    """sensor first-order low-pass corner [Hz] (0 = off)"""
    mode2_freq: float = 4.2e3
    """unmodelled second mode natural frequency [Hz]"""
    mode2_zeta: float = 0.01
    """second mode damping ratio [-]"""
    mode2_kappa: float = 0.01
    """second mode static participation [-] (0 = off)"""
    coupling_xy: float = 0.01
    """X-Y cross-coupling, force kappa_xy*k*x_other [-] (0 = off)"""
    creep_amplitude: float = 0.0
    """Kelvin-Voigt creep amplitude relative to F/k, split over the two elements [-] (0 = off)"""
    creep_tau: tuple[float, float] = (1.0, 10.0)
    """creep time constants [s]"""
    payload_mass: float = 0.0
    """a payload mounted on the platform: moving mass added to every axis's true mass [kg] (0 = off)"""
    contact_stiffness: float = 0.0
    """an elastic object touched by the end effector: its stiffness k_c relative to the axis's k [-]
    (0 = off); it pushes back with k_c (x - x_c) + c_c x' while x > x_c and never pulls"""
    contact_position: float = 15e-6
    """the position x_c at the sensor point where the object's surface is [m]: the contact engages
    above it and releases below it"""
    contact_damping: float = 0.0
    """the object's damping c_c [N*s/m] (acts only in contact)"""
    input_play: tuple[tuple[float, float], ...] = ()
    """input-side Prandtl-Ishlinskii hysteresis on the held DAC voltage: (radius [V], weight [-]) of
    each play operator, at most 8; the input's own weight is 1 - sum(weights) (empty = off)"""
    mismatch: Mismatch | None = field(default_factory=Mismatch)
    """true-vs-nominal parameter deviation (None = the plant is exactly the nominal model)"""

    def __post_init__(self):
        for name in ("noise_rms", "slew_rate", "amp_bandwidth", "sensor_bandwidth", "mode2_kappa",
                     "coupling_xy", "creep_amplitude", "mode2_zeta"):
            object.__setattr__(self, name, real(f"realism.{name}", getattr(self, name), nonnegative=True))
        for name in ("adc_range", "dac_range", "mode2_freq"):
            object.__setattr__(self, name, real(f"realism.{name}", getattr(self, name), positive=True))
        for name in ("adc_bits", "dac_bits"):
            object.__setattr__(self, name, integer(f"realism.{name}", getattr(self, name), low=0, high=32))
        object.__setattr__(self, "delay_samples", integer("realism.delay_samples", self.delay_samples, low=0, high=7))
        tau = tuple(real("realism.creep_tau", v, positive=True) for v in self.creep_tau)
        if len(tau) != 2:
            raise ParameterError(f"realism.creep_tau must hold 2 time constants, got {self.creep_tau!r}")
        object.__setattr__(self, "creep_tau", tau)
        object.__setattr__(self, "payload_mass", real("realism.payload_mass", self.payload_mass, nonnegative=True))
        object.__setattr__(self, "contact_stiffness",
                           real("realism.contact_stiffness", self.contact_stiffness, nonnegative=True))
        object.__setattr__(self, "contact_position", real("realism.contact_position", self.contact_position))
        object.__setattr__(self, "contact_damping", real("realism.contact_damping", self.contact_damping,
                                                         nonnegative=True))
        object.__setattr__(self, "input_play", _input_play(self.input_play))
        if self.mismatch is not None and not isinstance(self.mismatch, Mismatch):
            raise ParameterError(f"realism.mismatch must be a Mismatch or None, got {self.mismatch!r}")

    @classmethod
    def ideal(cls) -> "Realism":
        """no noise, quantisation, delay, lags, second mode, coupling, creep or mismatch"""
        return cls(noise_rms=0.0, adc_bits=0, dac_bits=0, delay_samples=0, slew_rate=0.0,
                   amp_bandwidth=0.0, sensor_bandwidth=0.0, mode2_kappa=0.0, coupling_xy=0.0,
                   creep_amplitude=0.0, mismatch=None)

    @property
    def is_ideal(self) -> bool:
        return self == Realism.ideal()

    def replace(self, **changes) -> "Realism":
        return dataclasses.replace(self, **changes)

    def io_lag_s(self, fs: float) -> float:
        """effective loop lag of the IO chain at sampling rate fs [s]: delay + ZOH + lags (METHOD §3.8)"""
        lag = (self.delay_samples + 0.5) / fs
        if self.amp_bandwidth > 0:
            lag += 1.0 / (2 * np.pi * self.amp_bandwidth)
        if self.sensor_bandwidth > 0:
            lag += 1.0 / (2 * np.pi * self.sensor_bandwidth)
        return lag

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["creep_tau"] = list(self.creep_tau)
        d["input_play"] = [list(op) for op in self.input_play]
        return d


#: most play operators of ``Realism.input_play`` (the kernel's fixed-size input state)
MAX_PLAY = 8


def _input_play(ops) -> tuple:
    """validated (radius [V], weight) pairs of the input-side play operators"""
    try:
        pairs = [tuple(op) for op in ops]
    except TypeError:
        raise ParameterError(f"realism.input_play must be a list of [radius_V, weight] pairs, got {ops!r}") from None
    if len(pairs) > MAX_PLAY:
        raise ParameterError(f"realism.input_play holds at most {MAX_PLAY} play operators, got {len(pairs)}")
    out = []
    for i, op in enumerate(pairs):
        if len(op) != 2:
            raise ParameterError(f"realism.input_play[{i}] must be a [radius_V, weight] pair, got {op!r}")
        out.append((real(f"realism.input_play[{i}] radius", op[0], positive=True),
                    real(f"realism.input_play[{i}] weight", op[1], nonnegative=True)))
    total = sum(w for _, w in out)
    if total > 1.0:
        raise ParameterError(f"realism.input_play weights must sum to at most 1 (the input keeps 1 - sum), "
                             f"got {total:g}")
    return tuple(out)


#: the two parameter sets printed in the seed (METHOD §1.8), verbatim, with the unit hypothesis;
#: they are documentation only and are never used for design
REPORTED_IDENTIFICATION_SETS: tuple[dict, ...] = (
    {
        "excitation": "u_X = 1 - sin(10*pi*t + pi/2) V (paper-sine)",
        "verbatim": {"sigma0X": "30, 500", "sigma1X": "20, 500", "beta0X": "1250", "beta1X": "15", "beta2X": "1005"},
        "values": {"sigma0": 30500.0, "sigma1": 20500.0, "beta0": 1250.0, "beta1": 15.0, "beta2": 1005.0},
        "unit_hypothesis": "SI: x in m, force in N; '30, 500' read as 30 500 (thousands separator)",
    },
    {
        "excitation": "u_X = 3 - 1.8 sin(40*pi*t + pi/2) - 1.2 sin(32*pi*t + pi/2) V (paper-multi)",
        "verbatim": {"sigma0X": "1 x 10^-3", "sigma1X": "2 x 10^-5", "beta0X": "1.06 x 10^4", "beta1X": "52.5", "beta2X": "1.15 x 10^-4"},
        "values": {"sigma0": 1e-3, "sigma1": 2e-5, "beta0": 1.06e4, "beta1": 52.5, "beta2": 1.15e-4},
        "unit_hypothesis": "x in nm (sigma1 = 2e-5 1/nm = 2e4 1/m matches set 1), force unit unknown (about x114 from set 1)",
    },
)


def _default_coupling() -> tuple:
    return ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True, slots=True, kw_only=True)
class Stage:
    """A three-axis piezo stage: nominal parameters per axis, realism and cross-coupling.

    ``coupling[i][j]`` is the *shape* of the cross-coupling: the force on axis i from axis j is
    ``realism.coupling_xy * coupling[i][j] * k_i * x_j``. The default couples X and Y only.

    ``x``, ``y``, ``z``: the nominal :class:`StageParams` of each axis; ``realism``: the
    :class:`Realism` items; ``name``: a label for reports and files.
    """

    x: StageParams = field(default_factory=StageParams)
    y: StageParams = field(default_factory=StageParams)
    z: StageParams = field(default_factory=StageParams)
    realism: Realism = field(default_factory=Realism)
    coupling: tuple = field(default_factory=_default_coupling)
    name: str = "digital-twin"

    def __post_init__(self):
        for ax in AXES:
            if not isinstance(getattr(self, ax), StageParams):
                raise ParameterError(f"Stage.{ax} must be a StageParams, got {type(getattr(self, ax)).__name__}")
        if not isinstance(self.realism, Realism):
            raise ParameterError(f"Stage.realism must be a Realism, got {type(self.realism).__name__}")
        c = np.asarray(self.coupling, dtype=float)
        if c.shape != (3, 3) or not np.all(np.isfinite(c)):
            raise ParameterError(f"Stage.coupling must be a finite 3x3 matrix, got {np.asarray(self.coupling)!r}")
        object.__setattr__(self, "coupling", tuple(tuple(float(v) for v in row) for row in c))

    def nominal_params(self, axis: str = "x") -> StageParams:
        """the parameters a controller designer sees for ``axis``"""
        return getattr(self, choice("axis", axis, AXES))

    def true_params(self, axis: str = "x") -> StageParams:
        """the parameters the simulated plant uses for ``axis`` (mismatch applied)"""
        p = self.nominal_params(axis)
        return p if self.realism.mismatch is None else self.realism.mismatch.apply(p)

    def coupling_matrix(self) -> np.ndarray:
        """force coupling kappa_ij [-]: force on i = kappa_ij * k_i * x_j"""
        return self.realism.coupling_xy * np.asarray(self.coupling, dtype=float)

    def ideal(self) -> "Stage":
        """the same stage with every realism item off (the bare model of Eq. (1)-(6))"""
        return dataclasses.replace(self, realism=Realism.ideal())

    def replace(self, **changes) -> "Stage":
        return dataclasses.replace(self, **changes)

    @property
    def reported_identification_sets(self) -> tuple[dict, ...]:
        """the seed's two parameter sets, verbatim, with their unit hypothesis (not used for design)"""
        return REPORTED_IDENTIFICATION_SETS


def digital_twin(*, ideal: bool = False, **realism) -> Stage:
    """The built-in digital twin of the paper's three-axis stage (METHOD §1.5 and §6.5).

    ``ideal=True`` gives the bare model of Eq. (1)-(6) (no noise, quantisation, delay, lags, second
    mode, coupling or mismatch). Keyword arguments override single :class:`Realism` fields, e.g.
    ``digital_twin(noise_rms=0.0)``.
    """
    base = Realism.ideal() if ideal else Realism()
    try:
        r = dataclasses.replace(base, **realism)
    except TypeError as exc:
        names = sorted(f.name for f in dataclasses.fields(Realism))
        raise ParameterError(f"unknown realism option in {sorted(realism)}; known: {names}") from exc
    return Stage(realism=r)
