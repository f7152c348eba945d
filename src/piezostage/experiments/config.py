"""The experiment suite as data: a TOML file, declared as a schema, validated into frozen config objects.

The suite of the paper's study ships as ``suite.toml`` next to this module (:func:`default_config_path`);
users write their own with the same keys and pass it to ``piezostage reproduce --config FILE``.
:func:`load_config` reads and validates a file; every mistake (unknown key, bad value, unknown
controller, a reference outside the stage's reachable band) raises :class:`~piezostage.errors.ConfigError`
with the key, the rule and what was received, before any long work starts.

Every key is declared once, as a field of a pydantic model below: its TOML name (the alias), its
type, its default (in the unit of the key name) and its allowed range. Units follow the key names
(``*_um`` micrometres, ``*_s`` seconds, ``*_hz`` hertz, ``*_deg`` degrees); the config objects hold
SI values (m, s, Hz, rad) under the attribute names (``span_um = 20.0`` -> ``.span == 20e-6``).

Adding a key: one field in the model of its table (``alias=`` the TOML name, ``Um()``/``Deg`` for a
unit conversion, ``Field(gt=..., le=...)`` for its range); a cross-key rule goes into the model's
``model_validator``. Adding a reference kind: one ``_Reference`` subclass with ``kind: Literal[...]``
and a ``signal()`` method, added to :data:`ReferenceConfig`.
"""

import dataclasses
import tomllib
import zlib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import (AfterValidator, BeforeValidator, Field, PlainSerializer, PrivateAttr, ValidationError,
                      ValidationInfo, field_validator, model_validator)

# the controller kinds the suite can run: the registered controller families (nothing else in this module
# names a controller)
from ..controllers import registry as _registry
from ..errors import ConfigError, PiezostageError
from ..models.params import StageParams
from ..models.statics import reachable_band
from ..models.twin import AXES, Mismatch, Realism, Stage
from .robustness import QUICK_DRAWS, ROBUST_DRAWS
from ._schema import Deg, Rule, Table, Um, as_tuple, checked_by, message, names, overrides, set_values

__all__ = [
    "CONTROLLERS",
    "controller_kinds",
    "ReferenceConfig",
    "SineReference",
    "MultiReference",
    "TransientReference",
    "AISMCOptions",
    "ExperimentConfig",
    "IdentificationConfig",
    "PlantConfig",
    "SuiteConfig",
    "default_config_path",
    "load_config",
    "parse_config",
    "derived_seed",
    "reachable_band",
    "reference_bounds",
    "check_reachable",
]


def controller_kinds() -> tuple[str, ...]:
    """the controller kinds a suite may name: every registered family, in canonical (report) order"""
    return _registry.names()


def excitation_names() -> tuple[str, ...]:
    """the open-loop excitations an identification may record"""
    from ..signals import EXCITATIONS

    return tuple(EXCITATIONS)


#: the AISMC design variants a suite may name (design_aismc's ``variant``)
AISMC_VARIANTS = ("robust", "as-written")

#: the built-in controller families: the paper's AISMC and the three baselines of METHOD §5
CONTROLLERS = _registry.builtin_names()


def default_config_path() -> Path:
    """path of the suite shipped with the package (``piezostage/experiments/suite.toml``)"""
    return Path(str(resources.files("piezostage.experiments").joinpath("suite.toml")))


def derived_seed(seed: int, name: str) -> int:
    """the noise seed of experiment ``name`` under master ``seed`` (stable across suites and orders)"""
    return (int(seed) * 1_000_003 + zlib.crc32(name.encode("utf-8"))) % 2**31


# ------------------------------------------------------------------------------------------------
# shared types
# ------------------------------------------------------------------------------------------------
Controllers = names("controller", "controllers", controller_kinds)
Axes = names("axis", "axes", lambda: AXES)
Excitations = names("excitation", "excitations", excitation_names)
Seed = Annotated[int, Field(ge=0, le=2**31 - 1)]


def _file_safe(name: str) -> str:
    if not name or any(ch in name for ch in '/\\:*?"<>| ') or name.startswith("."):
        raise Rule(f"{{where}} must be a plain file-name-safe word like 'sine-10hz', got {name!r}")
    return name


# ------------------------------------------------------------------------------------------------
# realism switches: derived from the fields of Realism and Mismatch, checked by their own rules
# ------------------------------------------------------------------------------------------------
_MismatchTable = overrides(Mismatch, {})


def _mismatch_switch(v):
    return {} if v is True else (None if v is False else v)


_MismatchValue = Annotated[_MismatchTable, AfterValidator(lambda t: Mismatch(**set_values(t)))]
def _pairs(v):
    return tuple(as_tuple(op) for op in v) if isinstance(v, (list, tuple)) else v


_RealismTable = overrides(Realism, {
    "mismatch": Annotated[_MismatchValue | None, BeforeValidator(_mismatch_switch)],
    "input_play": Annotated[tuple[tuple[float, float], ...], BeforeValidator(_pairs),
                            checked_by(Realism, "input_play")]})

#: ``Realism`` field -> value overrides (``mismatch``: true, false or a table of ``Mismatch`` fields)
RealismOverrides = Annotated[_RealismTable, AfterValidator(set_values),
                             PlainSerializer(lambda d: {k: dataclasses.asdict(v) if isinstance(v, Mismatch) else v
                                                        for k, v in d.items()})]


# ------------------------------------------------------------------------------------------------
# references (METHOD §6.1)
# ------------------------------------------------------------------------------------------------
class _Reference(Table):
    kind: str

    def signal(self, phase: float = 0.0):
        """the :class:`~piezostage.signals.Signal` of this reference (``phase`` [rad] for sines)"""
        raise NotImplementedError


class SineReference(_Reference):
    """biased sinusoid x_d = bias + (span/2)(1 - cos(2 pi f t + phase))"""

    kind: Literal["sine"]
    frequency: float = Field(alias="frequency_hz", gt=0, le=5e3, description="frequency [Hz]")
    span: Um(gt=0) = Field(20.0, alias="span_um", description="peak-to-peak span [m]")
    bias: Um() = Field(10.0, alias="bias_um", description="lowest point [m]")

    def signal(self, phase: float = 0.0):
        from ..signals import sine_reference

        return sine_reference(self.frequency, span=self.span, bias=self.bias, phase=phase)


class MultiReference(_Reference):
    """the seed's multi-frequency input shape scaled to displacement"""

    kind: Literal["multi"]
    amplitude: Um(gt=0) = Field(5.0, alias="amplitude_um", description="scale A [m]")
    bias: Um() = Field(10.0, alias="bias_um", description="lowest point [m]")

    def signal(self, phase: float = 0.0):
        from ..signals import multi_reference

        return multi_reference(amplitude=self.amplitude, bias=self.bias)


class TransientReference(_Reference):
    """finite-time test: the stage rests at 0 while x_d = mean + amplitude sin(2 pi f t)"""

    kind: Literal["transient"]
    mean: Um() = Field(20.0, alias="mean_um", description="mean [m]")
    amplitude: Um(ge=0) = Field(10.0, alias="amplitude_um", description="amplitude [m]")
    frequency: float = Field(10.0, alias="frequency_hz", gt=0, le=5e3, description="frequency [Hz]")

    def signal(self, phase: float = 0.0):
        from ..signals import transient_reference

        return transient_reference(mean=self.mean, amplitude=self.amplitude, frequency=self.frequency)


#: a reference table, told apart by its ``kind``
ReferenceConfig = Annotated[Union[SineReference, MultiReference, TransientReference], Field(discriminator="kind")]


# ------------------------------------------------------------------------------------------------
# tables
# ------------------------------------------------------------------------------------------------
def _aismc_rule(o: "AISMCOptions") -> str | None:
    if o.T_f is not None and o.tau_min is not None and o.tau_min >= o.T_f:
        return f"tau_min_s ({o.tau_min:g}) must be smaller than T_f_s ({o.T_f:g})"
    return None


class AISMCOptions(Table):
    """Design options of the AISMC for one experiment (passed to ``design_aismc``; None: its default)."""

    mode: Annotated[Literal["lqr", "fixed-time"], BeforeValidator(lambda v: "fixed-time" if v == "fixed_time" else v)] = Field(
        "lqr", description="nominal law (METHOD §3.3); the old spelling fixed_time is read as fixed-time")
    bandwidth: float | None = Field(None, alias="bandwidth_hz", gt=0, le=1e4, description="nominal bandwidth f_n [Hz]")
    T_f: float | None = Field(None, alias="T_f_s", gt=0, le=1.0, description="fixed final time [s]")
    tau_min: float | None = Field(None, alias="tau_min_s", gt=0, le=1.0, description="switch-over time-to-go [s]")
    fixed_time_bandwidth: float | None = Field(None, alias="fixed_time_bandwidth_hz", ge=0, le=1e4,
                                               description="bandwidth [Hz] of the LQR whose Q weights the cost")
    variant: Literal[AISMC_VARIANTS] | None = Field(
        None, description="design variant (design_aismc's variant; None: 'robust'): 'as-written' is METHOD §3.8 "
                          "as written (rule bandwidth, tau_p = tau_v = 0, no stiffness estimate)")

    @model_validator(mode="after")
    def _rules(self):
        msg = _aismc_rule(self)
        if msg:
            raise ValueError(msg)
        return self


class CompareTable(Table):
    """[compare]: METHOD as written, side by side (issue 11 item 8), reported beside the study: the
    AISMC of another design variant as an extra column through every experiment the AISMC runs, and
    a second study variant that designs every controller from the other design model, on the
    experiments named (the headline ones: a second full study would double the run time). Off unless
    a suite turns it on (the shipped one does)."""

    aismc_variant: Literal[AISMC_VARIANTS] | None = Field(
        None, description="the AISMC design variant of the extra column (None: no column); must differ from "
                          "[design.aismc] variant")
    design_model: Literal["identified", "nominal"] | None = Field(
        None, description="design model of the second study variant (None: none); must differ from study.design_model")
    experiments: Annotated[tuple[str, ...], BeforeValidator(as_tuple), Field(min_length=1)] | None = Field(
        None, description="experiments of the second study variant (None: all); under --quick those of the quick suite")


class QuickOverrides(Table):
    """what ``reproduce --quick`` changes in one experiment"""

    duration: float | None = Field(None, alias="duration_s", gt=0, le=60.0, description="[s] (None: as in full)")
    window: float | None = Field(None, alias="window_s", gt=0, description="[s] (None: min(window, duration))")


class ExperimentConfig(Table):
    """One tracking experiment: reference, duration, evaluation window, axes, controllers, seed."""

    name: Annotated[str, AfterValidator(_file_safe)]
    reference: ReferenceConfig
    duration: float = Field(alias="duration_s", gt=0, le=60.0, description="simulated time [s]")
    window: float = Field(alias="window_s", gt=0, description="evaluation window: the last seconds of the run [s]")
    axes: Axes = ("x",)
    phase: dict[Literal["x", "y", "z"], Deg] = Field({}, alias="phase_deg", description="axis -> phase of a sine [rad]")
    controllers: Controllers | None = Field(None, description="None: the study's controllers")
    aismc: AISMCOptions = Field(default_factory=AISMCOptions, description="over [design.aismc]")
    realism: RealismOverrides = Field({}, description="realism overrides for this experiment only")
    seed: Seed | None = Field(None, description="sensor-noise seed, the same for every controller (None: derived)")
    quick: QuickOverrides = Field(default_factory=QuickOverrides)

    @model_validator(mode="after")
    def _rules(self):
        if self.window > self.duration:
            raise ValueError(f"window_s ({self.window:g} s) must not exceed duration_s ({self.duration:g} s)")
        for a in self.phase:
            if a not in self.axes:
                raise Rule(f"{{where}}.phase_deg gives a phase for axis {a!r}, which the experiment does not "
                            f"drive (axes: {', '.join(self.axes)})")
        if self.phase and self.reference.kind != "sine":
            raise Rule(f"{{where}}.phase_deg only applies to 'sine' references, not {self.reference.kind!r}")
        qd, qw = self.quick_duration, self.quick_window
        if qw > qd:
            raise Rule(f"{{where}}.quick: window_s ({qw:g} s) must not exceed duration_s ({qd:g} s)")
        return self

    @property
    def quick_duration(self) -> float:
        """duration under --quick [s]"""
        return self.quick.duration if self.quick.duration is not None else self.duration

    @property
    def quick_window(self) -> float:
        """window under --quick [s]"""
        return self.quick.window if self.quick.window is not None else min(self.window, self.quick_duration)

    @property
    def t_window(self) -> float:
        """start of the evaluation window [s]"""
        return self.duration - self.window

    def signals(self) -> dict:
        """axis -> reference Signal"""
        return {a: self.reference.signal(self.phase.get(a, 0.0)) for a in self.axes}

    def to_dict(self) -> dict:
        d = super().to_dict()
        d.pop("quick", None)
        if not self.phase:
            d.pop("phase_deg")
        if not self.realism:
            d.pop("realism")
        if self.controllers is not None and "aismc" not in self.controllers:
            d.pop("aismc")
        return d


class IdentificationConfig(Table):
    """Open-loop identification records on the plant (the seed's excitations, axis x)."""

    family: Literal["hfm"] = "hfm"
    dynamics: Literal["full", "auto", "quasi-static"] = Field(
        "full", description="'full' (mass-spring-damper + hysteresis: what the baseline designs need)")
    excitations: Excitations = ("paper-sine", "paper-multi")
    design_record: str | None = Field(None, description="the excitation fitted (the others validate); None: "
                                                        "paper-multi if recorded, else the first")
    duration: float = Field(1.0, alias="duration_s", ge=0.05, le=60.0, description="length of each record [s]")
    seed: Seed | None = Field(None, description="None: derived from the study seed")

    @model_validator(mode="after")
    def _rules(self):
        if self.design_record is not None and self.design_record not in self.excitations:
            raise Rule(f"{{where}}.design_record must be one of the recorded excitations "
                        f"({', '.join(repr(e) for e in self.excitations)}); got {self.design_record!r}")
        return self


class PlantConfig(Table):
    """The simulated plant: the twin or a user's model, with realism."""

    model: str = Field("twin", description="'twin' or the path of a MODEL.json (its parameters become the "
                                           "plant's nominal parameters); relative to the config file")
    preset: Literal["full", "ideal"] = "full"
    realism: RealismOverrides = Field({}, description="Realism field -> value on top of the preset")
    coupling_proxy: bool = Field(True, description="an experiment that does not simulate a coupled axis gets its "
                                 "coupling force from that axis's reference (METHOD §6.5 item 8)")

    @field_validator("model")
    @classmethod
    def _model_file(cls, v: str, info: ValidationInfo) -> str:
        if v == "twin":
            return v
        base = (info.context or {}).get("base")
        if base is not None and not Path(v).is_absolute():
            v = str(Path(base) / v)
        if not Path(v).is_file():
            raise Rule(f"{{where}}: model file {v!r} does not exist (use \"twin\" or the path of a MODEL.json)")
        return v


class StudyTable(Table):
    """[study]: what every experiment shares"""

    name: str = "study"
    fs: float = Field(20000.0, alias="fs_hz", ge=1e3, le=1e5, description="control / sampling rate [Hz]")
    substeps: int = Field(10, ge=1, le=1000, description="RK4 steps per sample period")
    seed: Seed = Field(0, description="master seed: experiment noise seeds derive from it")
    controllers: Controllers = Field(default_factory=controller_kinds,
                                     description="run in every experiment unless it names its own")
    design_model: Literal["identified", "nominal"] = "identified"


class DesignTable(Table):
    """[design]: design defaults that experiments may override"""

    aismc: AISMCOptions = Field(default_factory=AISMCOptions)


class QuickTable(Table):
    """[quick]: what ``reproduce --quick`` runs"""

    experiments: Annotated[tuple[str, ...], BeforeValidator(as_tuple), Field(min_length=1)] | None = None
    identification_duration: float | None = Field(None, alias="identification_duration_s", ge=0.05, le=60.0)


def _uncertainty_text(v: str) -> str:
    from ..errors import ParameterError
    from ..scale.uncertainty import Uncertainty

    try:
        Uncertainty.parse(v)
    except ParameterError as exc:
        raise Rule(f"{{where}}: {exc}") from None
    return v


class RobustnessTable(Table):
    """[robustness]: every controller on the same uncertain plants (issue 10); off unless a suite
    turns it on (the shipped one does); the defaults are the issue's set (uniform +-30 % in m, k,
    beta0, sigma1, psi3, +-10 % in T), 256 draws (64 in --quick)"""

    enabled: bool = False
    uncertainty: Annotated[str, AfterValidator(_uncertainty_text)] | None = Field(
        None, description="relative spreads, the text of `piezostage monte-carlo --spread` (None: the "
                          "default set of the robust design, tuning.DEFAULT_UNCERTAINTY)")
    draws: int = Field(ROBUST_DRAWS, ge=1, le=100_000)
    quick_draws: int = Field(QUICK_DRAWS, ge=1, le=100_000, description="draws under --quick")
    seed: Seed | None = Field(None, description="None: derived from the study seed")


class SuiteConfig(Table):
    """A validated experiment suite (see ``suite.toml``). Build it with :func:`parse_config` or
    :func:`load_config`; every experiment's seed, controllers and AISMC options are resolved."""

    study: StudyTable = Field(default_factory=StudyTable)
    plant: PlantConfig = Field(default_factory=PlantConfig)
    identification: IdentificationConfig = Field(default_factory=IdentificationConfig)
    design: DesignTable = Field(default_factory=DesignTable)
    robustness: RobustnessTable = Field(default_factory=RobustnessTable)
    compare: CompareTable = Field(default_factory=CompareTable)
    quick_table: QuickTable = Field(default_factory=QuickTable, alias="quick")
    experiments: Annotated[tuple[ExperimentConfig, ...], BeforeValidator(as_tuple), Field(min_length=1)] = Field(
        alias="experiment")

    _source: str = PrivateAttr("<dict>")
    _quick: bool = PrivateAttr(False)

    @model_validator(mode="after")
    def _resolve(self):
        names = [e.name for e in self.experiments]
        for n in names:
            if names.count(n) > 1:
                raise ConfigError(f"experiment name {n!r} is used twice; names must be unique")
        exps = []
        for e in self.experiments:
            aismc = self.design.aismc.model_copy(update=set_values(e.aismc))
            msg = _aismc_rule(aismc)
            if msg:
                raise ConfigError(f"experiment {e.name!r}.aismc: {msg}")
            exps.append(e.model_copy(update={
                "controllers": e.controllers if e.controllers is not None else self.study.controllers,
                "aismc": aismc, "seed": e.seed if e.seed is not None else derived_seed(self.study.seed, e.name)}))
        ic = self.identification
        ident = ic.model_copy(update={
            "design_record": ic.design_record or ("paper-multi" if "paper-multi" in ic.excitations else ic.excitations[0]),
            "seed": ic.seed if ic.seed is not None else derived_seed(self.study.seed, "identification")})
        cmp = self.compare
        main_variant = self.design.aismc.variant or "robust"
        if cmp.aismc_variant is not None and cmp.aismc_variant == main_variant:
            raise ConfigError(f"compare.aismc_variant is {cmp.aismc_variant!r}, the variant of the study's own AISMC "
                              f"([design.aismc] variant = {main_variant!r}); name the other one ("
                              f"{', '.join(repr(v) for v in AISMC_VARIANTS if v != main_variant)}) or leave it out")
        if cmp.design_model is not None and cmp.design_model == self.study.design_model:
            raise ConfigError(f"compare.design_model is {cmp.design_model!r}, the study's own design model "
                              f"(study.design_model); name the other one or leave it out")
        for n in cmp.experiments or ():
            if n not in names:
                raise ConfigError(f"compare.experiments names {n!r}, which is not an experiment of this config; "
                                  f"experiments: {', '.join(names)}")
        qt = self.quick_table
        for n in qt.experiments or ():
            if n not in names:
                raise ConfigError(f"quick.experiments names {n!r}, which is not an experiment of this config; "
                                  f"experiments: {', '.join(names)}")
        return self.model_copy(update={"experiments": tuple(exps), "identification": ident})

    # -- [study] --------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.study.name

    @property
    def fs(self) -> float:
        """sampling rate [Hz]"""
        return self.study.fs

    @property
    def substeps(self) -> int:
        return self.study.substeps

    @property
    def seed(self) -> int:
        return self.study.seed

    @property
    def controllers(self) -> tuple[str, ...]:
        return self.study.controllers

    @property
    def design_model(self) -> str:
        return self.study.design_model

    @property
    def source(self) -> str:
        """the file the suite was read from (``<dict>`` for :func:`parse_config`)"""
        return self._source

    @property
    def quick(self) -> bool:
        """True once :meth:`for_quick` was applied"""
        return self._quick

    @property
    def quick_experiments(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self.quick_table.experiments or ()))

    def experiment(self, name: str) -> ExperimentConfig:
        """the experiment called ``name`` (a ConfigError naming the known ones otherwise)"""
        for e in self.experiments:
            if e.name == name:
                return e
        raise KeyError(name)

    @property
    def all_controllers(self) -> tuple[str, ...]:
        """controllers used by at least one experiment, in canonical order"""
        used = {c for e in self.experiments for c in e.controllers}
        return tuple(c for c in controller_kinds() if c in used)

    def for_quick(self) -> "SuiteConfig":
        """the --quick suite: the [quick] experiments with their quick overrides"""
        if self.quick:
            return self
        names = self.quick_experiments or tuple(e.name for e in self.experiments)
        exps = tuple(e.model_copy(update={"duration": e.quick_duration, "window": e.quick_window})
                     for e in self.experiments if e.name in names)
        ident = self.identification
        if self.quick_table.identification_duration is not None:
            ident = ident.model_copy(update={"duration": self.quick_table.identification_duration})
        out = self.model_copy(update={"experiments": exps, "identification": ident})
        out._quick = True
        return out

    def to_dict(self) -> dict:
        return {"name": self.name, "source": self.source, "quick": self.quick, "fs_hz": self.fs,
                "substeps": self.substeps, "seed": self.seed, "controllers": list(self.controllers),
                "design_model": self.design_model, "plant": self.plant.to_dict(),
                "robustness": self.robustness.to_dict(), "compare": self.compare.to_dict(),
                "identification": self.identification.to_dict(),
                "experiments": [e.to_dict() for e in self.experiments]}

    # -- the plant -------------------------------------------------------------------------------
    def realism(self, overrides: dict | None = None) -> Realism:
        """the plant's Realism (preset + [plant.realism] + ``overrides``)"""
        base = Realism() if self.plant.preset == "full" else Realism.ideal()
        try:
            return base.replace(**{**self.plant.realism, **(overrides or {})})
        except PiezostageError as exc:
            raise ConfigError(f"plant.realism: {exc}") from None

    def nominal_params(self) -> dict:
        """axis -> nominal StageParams of the plant (the twin's, or the user's MODEL.json)"""
        if self.plant.model == "twin":
            st = Stage()
            return {a: st.nominal_params(a) for a in AXES}
        p = _load_model_params(self.plant.model)
        return {a: p for a in AXES}

    def stage(self, overrides: dict | None = None) -> Stage:
        """the simulated plant as a :class:`Stage`

        ``overrides``: realism items to change for one experiment.
        """
        nom = self.nominal_params()
        name = "digital-twin" if self.plant.model == "twin" else f"model:{Path(self.plant.model).name}"
        return Stage(x=nom["x"], y=nom["y"], z=nom["z"], realism=self.realism(overrides), name=name)


def _load_model_params(path: str) -> StageParams:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"plant.model: model file {path!r} does not exist (use \"twin\" or the path of a MODEL.json)")
    try:
        from ..identification import load_model
    except ImportError:  # pragma: no cover - identification package missing
        load_model = None
    if load_model is not None:
        try:
            return load_model(p).params
        except PiezostageError as exc:
            raise ConfigError(f"plant.model: cannot use {path!r}: {exc}") from None
    import json

    try:  # a bare StageParams dict (or {"params": {...}})
        d = json.loads(p.read_text())
        return StageParams.from_dict(d.get("params", d))
    except (ValueError, PiezostageError, AttributeError) as exc:
        raise ConfigError(f"plant.model: cannot read stage parameters from {path!r}: {exc}") from None


# ------------------------------------------------------------------------------------------------
# reading, and turning the schema's errors into one ConfigError that names key, rule and value
# ------------------------------------------------------------------------------------------------
def load_config(path=None) -> SuiteConfig:
    """read and validate an experiment suite TOML file (default: the shipped ``suite.toml``)

    ``path``: the TOML file (default the shipped ``suite.toml``).
    """
    p = default_config_path() if path is None else Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config path {str(p)!r} is a folder, not a TOML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file {str(p)!r}: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None
    return parse_config(data, source=str(p), base=p.parent)


def parse_config(data: dict, *, source: str = "<dict>", base=None) -> SuiteConfig:
    """validate a suite given as a dict (the parsed TOML); a relative ``plant.model`` path is taken
    relative to ``base`` (the config file's folder; default the working directory)

    ``data``: the dict; ``source``: its name in error messages.
    """
    try:
        cfg = SuiteConfig.model_validate(data, context={"base": base})
    except ValidationError as exc:
        raise ConfigError(message(exc.errors(include_url=False)[0], data, SuiteConfig)) from None
    cfg._source = source
    return cfg


# ------------------------------------------------------------------------------------------------
# the reachable band (METHOD §1.3 P4) of every experiment's reference
# ------------------------------------------------------------------------------------------------
def reference_bounds(exp: ExperimentConfig) -> dict:
    """axis -> (min, max) of the reference over the run [m]"""
    n = max(2001, min(200_001, int(exp.duration * 20_000) + 1))
    t = np.linspace(0.0, exp.duration, n)
    out = {}
    for a, sig in exp.signals().items():
        v = sig(t)
        out[a] = (float(v.min()), float(v.max()))
    return out


def check_reachable(config: SuiteConfig) -> dict:
    """raise ConfigError if a reference leaves the reachable band of the plant's nominal model;
    returns axis -> band [m]

    ``config``: the validated suite.
    """
    nominal = config.nominal_params()
    bands = {a: reachable_band(nominal[a]) for a in AXES}
    for e in config.experiments:
        for a, (lo, hi) in reference_bounds(e).items():
            blo, bhi = bands[a]
            if lo < blo or hi > bhi:
                raise ConfigError(
                    f"experiment {e.name!r}: the reference on axis {a} spans {lo * 1e6:.2f} to {hi * 1e6:.2f} um, "
                    f"outside the stage's reachable band {blo * 1e6:.2f} to {bhi * 1e6:.2f} um (bottom: the "
                    f"hysteresis loop offset at u = {nominal[a].u_min:g} V, METHOD §1.3 P4; top: u = "
                    f"{nominal[a].u_max:g} V); raise bias_um or reduce the span")
    return bands
