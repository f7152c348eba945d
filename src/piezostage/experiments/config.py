"""The experiment suite as data: a TOML file, validated into frozen config objects.

The suite of the paper's study ships as ``suite.toml`` next to this module (:func:`default_config_path`);
users write their own with the same keys and pass it to ``piezostage reproduce --config FILE``.
:func:`load_config` reads and validates a file; every mistake (unknown key, bad value, unknown
controller, a reference outside the stage's reachable band) raises :class:`~piezostage.errors.ConfigError`
with the key, the rule and what was received, before any long work starts.

Units follow the key names (``*_um`` micrometres, ``*_s`` seconds, ``*_hz`` hertz, ``*_deg``
degrees); the config objects hold SI values (m, s, Hz, rad).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
import zlib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .._validation import real
from ..errors import ConfigError, PiezostageError
from ..models.params import StageParams
from ..models.twin import AXES, Mismatch, Realism, Stage

__all__ = [
    "CONTROLLERS",
    "ReferenceConfig",
    "ExperimentConfig",
    "IdentificationConfig",
    "PlantConfig",
    "SuiteConfig",
    "default_config_path",
    "load_config",
    "parse_config",
    "reachable_band",
    "check_reachable",
]

#: controller names the suite knows: the paper's AISMC and the three baselines of METHOD §5
CONTROLLERS = ("aismc", "pid", "smc", "smc-pi")
#: hysteresis families an identification may use
FAMILIES = ("hfm",)
EXCITATION_NAMES = ("seed-sine", "seed-multi")
AISMC_MODES = ("lqr", "fixed_time")
REFERENCE_KINDS = ("sine", "multi", "transient")

_UM = 1e-6


def default_config_path() -> Path:
    """path of the suite shipped with the package (``piezostage/experiments/suite.toml``)"""
    return Path(str(resources.files("piezostage.experiments").joinpath("suite.toml")))


# ------------------------------------------------------------------------------------------------
# small validation helpers: every message names the key (dotted path), the rule and the value
# ------------------------------------------------------------------------------------------------
def _keys(where: str, table, allowed, required=()) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table (key = value pairs), got {_show(table)}")
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r} in {where}; allowed keys: {', '.join(allowed)}")
    for k in required:
        if k not in table:
            raise ConfigError(f"{where} is missing the required key {k!r}")
    return table


def _show(v) -> str:
    return f"{v!r} ({type(v).__name__})"


def _num(where: str, v, *, positive=False, nonnegative=False, low=None, high=None) -> float:
    return real(where, v, positive=positive, nonnegative=nonnegative, low=low, high=high, error=ConfigError)


def _int(where: str, v, *, low=None, high=None) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise ConfigError(f"{where} must be an integer, got {_show(v)}")
    if low is not None and v < low:
        raise ConfigError(f"{where} must be >= {low}, got {v}")
    if high is not None and v > high:
        raise ConfigError(f"{where} must be <= {high}, got {v}")
    return int(v)


def _str(where: str, v, options=None) -> str:
    if not isinstance(v, str):
        raise ConfigError(f"{where} must be a string, got {_show(v)}")
    if options is not None and v not in options:
        raise ConfigError(f"{where} must be one of {', '.join(repr(o) for o in options)}; got {v!r}")
    return v


def _controllers(where: str, v) -> tuple[str, ...]:
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{where} must be a non-empty list of controller names ({', '.join(CONTROLLERS)}), got {_show(v)}")
    out = []
    for name in v:
        if not isinstance(name, str) or name not in CONTROLLERS:
            raise ConfigError(f"unknown controller {name!r} in {where}; known controllers: {', '.join(CONTROLLERS)}")
        if name in out:
            raise ConfigError(f"{where} lists controller {name!r} twice")
        out.append(name)
    return tuple(out)


def _axes(where: str, v) -> tuple[str, ...]:
    if not isinstance(v, list) or not v:
        raise ConfigError(f"{where} must be a non-empty list of axes ('x', 'y', 'z'), got {_show(v)}")
    out = []
    for a in v:
        if a not in AXES:
            raise ConfigError(f"unknown axis {a!r} in {where}; axes are 'x', 'y', 'z'")
        if a in out:
            raise ConfigError(f"{where} lists axis {a!r} twice")
        out.append(a)
    return tuple(out)


# ------------------------------------------------------------------------------------------------
# config objects
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, kw_only=True)
class ReferenceConfig:
    """A reference trajectory (METHOD §6.1), SI values: positions in m, frequency in Hz."""

    kind: str
    """'sine', 'multi' or 'transient'"""
    frequency: float = 0.0
    """sine / transient frequency [Hz]"""
    span: float = 20e-6
    """sine peak-to-peak span [m]"""
    bias: float = 10e-6
    """sine / multi lowest point [m]"""
    amplitude: float = 5e-6
    """multi scale A / transient amplitude [m]"""
    mean: float = 20e-6
    """transient mean [m]"""

    def signal(self, phase: float = 0.0):
        """the :class:`~piezostage.signals.Signal` of this reference (``phase`` [rad] for sines)"""
        from ..signals import multi_reference, sine_reference, transient_reference

        if self.kind == "sine":
            return sine_reference(self.frequency, span=self.span, bias=self.bias, phase=phase)
        if self.kind == "multi":
            return multi_reference(amplitude=self.amplitude, bias=self.bias)
        return transient_reference(mean=self.mean, amplitude=self.amplitude, frequency=self.frequency)

    def to_dict(self) -> dict:
        if self.kind == "sine":
            return {"kind": "sine", "frequency_hz": self.frequency, "span_um": self.span * 1e6, "bias_um": self.bias * 1e6}
        if self.kind == "multi":
            return {"kind": "multi", "amplitude_um": self.amplitude * 1e6, "bias_um": self.bias * 1e6}
        return {"kind": "transient", "mean_um": self.mean * 1e6, "amplitude_um": self.amplitude * 1e6,
                "frequency_hz": self.frequency}


_REF_KEYS = {
    "sine": ("kind", "frequency_hz", "span_um", "bias_um"),
    "multi": ("kind", "amplitude_um", "bias_um"),
    "transient": ("kind", "mean_um", "amplitude_um", "frequency_hz"),
}


def _reference(where: str, t) -> ReferenceConfig:
    if not isinstance(t, dict):
        raise ConfigError(f"{where} must be a table such as {{ kind = \"sine\", frequency_hz = 10.0 }}, got {_show(t)}")
    if "kind" not in t:
        _missing(where, "kind")
    kind = _str(f"{where}.kind", t["kind"], REFERENCE_KINDS)
    _keys(where, t, _REF_KEYS[kind])
    if kind == "sine":
        if "frequency_hz" not in t:
            _missing(where, "frequency_hz")
        return ReferenceConfig(kind=kind, frequency=_num(f"{where}.frequency_hz", t["frequency_hz"], positive=True, high=5e3),
                               span=_num(f"{where}.span_um", t.get("span_um", 20.0), positive=True) / 1e6,
                               bias=_num(f"{where}.bias_um", t.get("bias_um", 10.0)) / 1e6)
    if kind == "multi":
        return ReferenceConfig(kind=kind,
                               amplitude=_num(f"{where}.amplitude_um", t.get("amplitude_um", 5.0), positive=True) / 1e6,
                               bias=_num(f"{where}.bias_um", t.get("bias_um", 10.0)) / 1e6)
    return ReferenceConfig(kind=kind, mean=_num(f"{where}.mean_um", t.get("mean_um", 20.0)) / 1e6,
                           amplitude=_num(f"{where}.amplitude_um", t.get("amplitude_um", 10.0), nonnegative=True) / 1e6,
                           frequency=_num(f"{where}.frequency_hz", t.get("frequency_hz", 10.0), positive=True, high=5e3))


def _missing(where: str, key: str):
    raise ConfigError(f"{where} is missing the required key {key!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class AISMCOptions:
    """Design options of the AISMC for one experiment (passed to ``design_aismc``)."""

    mode: str = "lqr"
    """nominal law: 'lqr' or 'fixed_time' (METHOD §3.3)"""
    bandwidth: float | None = None
    """nominal bandwidth f_n [Hz] (None: the design default, 400 Hz)"""
    T_f: float | None = None
    """fixed final time of the fixed-time mode [s] (None: design default)"""
    tau_min: float | None = None
    """switch-over time-to-go of the fixed-time mode [s] (None: design default)"""
    fixed_time_bandwidth: float | None = None
    """bandwidth [Hz] of the LQR design whose Q weights the fixed-time cost (None: design default)"""

    def to_dict(self) -> dict:
        d = {"mode": self.mode}
        for key, name in _AISMC_FIELDS:
            if getattr(self, name) is not None:
                d[key] = getattr(self, name)
        return d


_AISMC_FIELDS = (("bandwidth_hz", "bandwidth"), ("T_f_s", "T_f"), ("tau_min_s", "tau_min"),
                 ("fixed_time_bandwidth_hz", "fixed_time_bandwidth"))
_AISMC_KEYS = ("mode",) + tuple(k for k, _ in _AISMC_FIELDS)


def _aismc(where: str, t, base: AISMCOptions) -> AISMCOptions:
    _keys(where, t, _AISMC_KEYS)
    changes = {}
    if "mode" in t:
        changes["mode"] = _str(f"{where}.mode", t["mode"], AISMC_MODES)
    if "bandwidth_hz" in t:
        changes["bandwidth"] = _num(f"{where}.bandwidth_hz", t["bandwidth_hz"], positive=True, high=1e4)
    if "T_f_s" in t:
        changes["T_f"] = _num(f"{where}.T_f_s", t["T_f_s"], positive=True, high=1.0)
    if "tau_min_s" in t:
        changes["tau_min"] = _num(f"{where}.tau_min_s", t["tau_min_s"], positive=True, high=1.0)
    if "fixed_time_bandwidth_hz" in t:
        changes["fixed_time_bandwidth"] = _num(f"{where}.fixed_time_bandwidth_hz", t["fixed_time_bandwidth_hz"],
                                               nonnegative=True, high=1e4)
    out = dataclasses.replace(base, **changes)
    if out.T_f is not None and out.tau_min is not None and out.tau_min >= out.T_f:
        raise ConfigError(f"{where}: tau_min_s ({out.tau_min:g}) must be smaller than T_f_s ({out.T_f:g})")
    return out


@dataclass(frozen=True, slots=True, kw_only=True)
class ExperimentConfig:
    """One tracking experiment: reference, duration, evaluation window, axes, controllers, seed."""

    name: str
    reference: ReferenceConfig
    duration: float
    """simulated time [s]"""
    window: float
    """evaluation window: the last ``window`` seconds of the run [s]"""
    axes: tuple[str, ...] = ("x",)
    phase: dict = field(default_factory=dict)
    """axis -> phase shift of a sine reference [rad]"""
    controllers: tuple[str, ...] = CONTROLLERS
    aismc: AISMCOptions = field(default_factory=AISMCOptions)
    realism: dict = field(default_factory=dict)
    """realism overrides for this experiment only (Realism field -> value)"""
    seed: int = 0
    """sensor-noise seed (the same for every controller: common random numbers)"""
    quick: dict = field(default_factory=dict)
    """overrides under --quick: {'duration': s, 'window': s}"""

    @property
    def t_window(self) -> float:
        """start of the evaluation window [s]"""
        return self.duration - self.window

    def signals(self) -> dict:
        """axis -> reference Signal"""
        return {a: self.reference.signal(self.phase.get(a, 0.0)) for a in self.axes}

    def to_dict(self) -> dict:
        d = {"name": self.name, "reference": self.reference.to_dict(), "duration_s": self.duration,
             "window_s": self.window, "axes": list(self.axes), "controllers": list(self.controllers),
             "seed": self.seed}
        if self.phase:
            d["phase_deg"] = {a: math.degrees(v) for a, v in self.phase.items()}
        if "aismc" in self.controllers:
            d["aismc"] = self.aismc.to_dict()
        if self.realism:
            d["realism"] = dict(self.realism)
        return d


@dataclass(frozen=True, slots=True, kw_only=True)
class IdentificationConfig:
    """Open-loop identification records on the plant (the seed's excitations, axis x)."""

    family: str = "hfm"
    excitations: tuple[str, ...] = EXCITATION_NAMES
    duration: float = 1.0
    """length of each open-loop record [s]"""
    design_record: str = "seed-multi"
    """the excitation the model is fitted to (the others validate it)"""
    dynamics: str = "full"
    """'full' (mass-spring-damper + hysteresis: what the baseline designs need), 'auto' or 'quasi-static'"""
    seed: int = 0
    quick_duration: float | None = None

    def to_dict(self) -> dict:
        return {"family": self.family, "dynamics": self.dynamics, "excitations": list(self.excitations),
                "design_record": self.design_record,
                "duration_s": self.duration, "seed": self.seed}


@dataclass(frozen=True, slots=True, kw_only=True)
class PlantConfig:
    """The simulated plant: the twin or a user's model, with realism."""

    model: str = "twin"
    """'twin' or the path of a MODEL.json (its parameters become the plant's nominal parameters)"""
    preset: str = "full"
    realism: dict = field(default_factory=dict)
    """Realism field -> value on top of the preset ('mismatch' -> bool or Mismatch field table)"""

    def to_dict(self) -> dict:
        return {"model": self.model, "preset": self.preset, "realism": dict(self.realism)}


@dataclass(frozen=True, slots=True, kw_only=True)
class SuiteConfig:
    """A validated experiment suite (see ``suite.toml``)."""

    name: str
    fs: float
    substeps: int
    seed: int
    controllers: tuple[str, ...]
    design_model: str
    plant: PlantConfig
    identification: IdentificationConfig
    experiments: tuple[ExperimentConfig, ...]
    quick_experiments: tuple[str, ...] = ()
    source: str = "<dict>"
    quick: bool = False
    """True once :meth:`for_quick` was applied"""

    def experiment(self, name: str) -> ExperimentConfig:
        for e in self.experiments:
            if e.name == name:
                return e
        raise KeyError(name)

    @property
    def all_controllers(self) -> tuple[str, ...]:
        """controllers used by at least one experiment, in canonical order"""
        used = {c for e in self.experiments for c in e.controllers}
        return tuple(c for c in CONTROLLERS if c in used)

    def for_quick(self) -> "SuiteConfig":
        """the --quick suite: the [quick] experiments with their quick overrides"""
        if self.quick:
            return self
        names = self.quick_experiments or tuple(e.name for e in self.experiments)
        exps = []
        for e in self.experiments:
            if e.name in names:
                exps.append(dataclasses.replace(e, duration=e.quick.get("duration", e.duration),
                                                window=e.quick.get("window", e.window)))
        ident = self.identification
        if ident.quick_duration is not None:
            ident = dataclasses.replace(ident, duration=ident.quick_duration)
        return dataclasses.replace(self, experiments=tuple(exps), identification=ident, quick=True)

    def to_dict(self) -> dict:
        return {"name": self.name, "source": self.source, "quick": self.quick, "fs_hz": self.fs,
                "substeps": self.substeps, "seed": self.seed, "controllers": list(self.controllers),
                "design_model": self.design_model, "plant": self.plant.to_dict(),
                "identification": self.identification.to_dict(),
                "experiments": [e.to_dict() for e in self.experiments]}

    # -- the plant -------------------------------------------------------------------------------
    def realism(self, overrides: dict | None = None) -> Realism:
        """the plant's Realism (preset + [plant.realism] + ``overrides``)"""
        base = Realism() if self.plant.preset == "full" else Realism.ideal()
        merged = {**self.plant.realism, **(overrides or {})}
        return _apply_realism(base, merged, "plant.realism")

    def nominal_params(self) -> dict:
        """axis -> nominal StageParams of the plant (the twin's, or the user's MODEL.json)"""
        if self.plant.model == "twin":
            st = Stage()
            return {a: st.nominal_params(a) for a in AXES}
        p = _load_model_params(self.plant.model)
        return {a: p for a in AXES}

    def stage(self, overrides: dict | None = None) -> Stage:
        """the simulated plant as a :class:`Stage`"""
        nom = self.nominal_params()
        name = "digital-twin" if self.plant.model == "twin" else f"model:{Path(self.plant.model).name}"
        return Stage(x=nom["x"], y=nom["y"], z=nom["z"], realism=self.realism(overrides), name=name)


_REALISM_FIELDS = tuple(f.name for f in dataclasses.fields(Realism))
_MISMATCH_FIELDS = tuple(f.name for f in dataclasses.fields(Mismatch))


def _realism_table(where: str, t) -> dict:
    _keys(where, t, _REALISM_FIELDS)
    out = {}
    for k, v in t.items():
        if k == "mismatch":
            if isinstance(v, bool):
                out[k] = v
            else:
                _keys(f"{where}.mismatch", v, _MISMATCH_FIELDS)
                out[k] = {mk: _num(f"{where}.mismatch.{mk}", mv, low=-0.9) for mk, mv in v.items()}
        elif k == "creep_tau":
            if not isinstance(v, list) or len(v) != 2:
                raise ConfigError(f"{where}.creep_tau must be a list of 2 time constants [s], got {_show(v)}")
            out[k] = [_num(f"{where}.creep_tau", x, positive=True) for x in v]
        elif k in ("adc_bits", "dac_bits", "delay_samples"):
            out[k] = _int(f"{where}.{k}", v, low=0, high=32 if k != "delay_samples" else 7)
        else:
            out[k] = _num(f"{where}.{k}", v, nonnegative=True)
    return out


def _apply_realism(base: Realism, d: dict, where: str) -> Realism:
    changes = {}
    for k, v in d.items():
        if k == "mismatch":
            changes[k] = (Mismatch() if v else None) if isinstance(v, bool) else Mismatch(**v)
        elif k == "creep_tau":
            changes[k] = tuple(v)
        else:
            changes[k] = v
    try:
        return base.replace(**changes)
    except PiezostageError as exc:
        raise ConfigError(f"{where}: {exc}") from None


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
# parsing
# ------------------------------------------------------------------------------------------------
_TOP = ("study", "plant", "identification", "design", "quick", "experiment")
_STUDY = ("name", "fs_hz", "substeps", "seed", "controllers", "design_model")
_PLANT = ("model", "preset", "realism")
_IDENT = ("family", "dynamics", "excitations", "design_record", "duration_s", "seed")
_QUICK = ("experiments", "identification_duration_s")
_EXP = ("name", "reference", "duration_s", "window_s", "axes", "phase_deg", "controllers", "aismc", "realism",
        "seed", "quick")
_EXP_QUICK = ("duration_s", "window_s")


def derived_seed(seed: int, name: str) -> int:
    """the noise seed of experiment ``name`` under master ``seed`` (stable across suites and orders)"""
    return (int(seed) * 1_000_003 + zlib.crc32(name.encode("utf-8"))) % 2**31


def load_config(path=None) -> SuiteConfig:
    """read and validate an experiment suite TOML file (default: the shipped ``suite.toml``)"""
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
    relative to ``base`` (the config file's folder; default the working directory)"""
    _keys("the config file (top level)", data, _TOP, required=("experiment",))
    study = _keys("[study]", data.get("study", {}), _STUDY)
    name = _str("study.name", study.get("name", "study"))
    fs = _num("study.fs_hz", study.get("fs_hz", 20000.0), low=1e3, high=1e5)
    substeps = _int("study.substeps", study.get("substeps", 10), low=1, high=1000)
    seed = _int("study.seed", study.get("seed", 0), low=0, high=2**31 - 1)
    controllers = _controllers("study.controllers", study.get("controllers", list(CONTROLLERS)))
    design_model = _str("study.design_model", study.get("design_model", "identified"), ("identified", "nominal"))

    plant_t = _keys("[plant]", data.get("plant", {}), _PLANT)
    model = _str("plant.model", plant_t.get("model", "twin"))
    if model != "twin" and base is not None and not Path(model).is_absolute():
        model = str(Path(base) / model)
    if model != "twin" and not Path(model).is_file():
        raise ConfigError(f"plant.model: model file {model!r} does not exist (use \"twin\" or the path of a MODEL.json)")
    plant = PlantConfig(model=model, preset=_str("plant.preset", plant_t.get("preset", "full"), ("full", "ideal")),
                        realism=_realism_table("[plant.realism]", plant_t.get("realism", {})))

    ident_t = _keys("[identification]", data.get("identification", {}), _IDENT)
    exc = ident_t.get("excitations", list(EXCITATION_NAMES))
    if not isinstance(exc, list) or not exc:
        raise ConfigError(f"identification.excitations must be a non-empty list of {', '.join(EXCITATION_NAMES)}, "
                          f"got {_show(exc)}")
    for e in exc:
        _str("identification.excitations", e, EXCITATION_NAMES)
    quick_t = _keys("[quick]", data.get("quick", {}), _QUICK)
    exc = list(dict.fromkeys(exc))
    default_record = "seed-multi" if "seed-multi" in exc else exc[0]
    design_record = _str("identification.design_record", ident_t.get("design_record", default_record), tuple(exc))
    ident = IdentificationConfig(
        design_record=design_record,
        dynamics=_str("identification.dynamics", ident_t.get("dynamics", "full"), ("full", "auto", "quasi-static")),
        family=_str("identification.family", ident_t.get("family", "hfm"), FAMILIES),
        excitations=tuple(exc),
        duration=_num("identification.duration_s", ident_t.get("duration_s", 1.0), low=0.05, high=60.0),
        seed=_int("identification.seed", ident_t.get("seed", derived_seed(seed, "identification")), low=0, high=2**31 - 1),
        quick_duration=(_num("quick.identification_duration_s", quick_t["identification_duration_s"], low=0.05, high=60.0)
                        if "identification_duration_s" in quick_t else None),
    )

    design_t = _keys("[design]", data.get("design", {}), ("aismc",))
    aismc_base = _aismc("[design.aismc]", design_t.get("aismc", {}), AISMCOptions())

    exps_t = data["experiment"]
    if not isinstance(exps_t, list) or not exps_t:
        raise ConfigError("the config needs at least one [[experiment]] table")
    exps = []
    for i, et in enumerate(exps_t):
        where = f"[[experiment]] #{i + 1}"
        if isinstance(et, dict) and isinstance(et.get("name"), str):
            where = f"experiment {et['name']!r}"
        exps.append(_experiment(where, et, controllers, aismc_base, seed))
    names = [e.name for e in exps]
    for n in names:
        if names.count(n) > 1:
            raise ConfigError(f"experiment name {n!r} is used twice; names must be unique")

    qnames = quick_t.get("experiments", names)
    if not isinstance(qnames, list) or not qnames:
        raise ConfigError(f"quick.experiments must be a non-empty list of experiment names, got {_show(qnames)}")
    for n in qnames:
        if n not in names:
            raise ConfigError(f"quick.experiments names {n!r}, which is not an experiment of this config; "
                              f"experiments: {', '.join(names)}")
    return SuiteConfig(name=name, fs=fs, substeps=substeps, seed=seed, controllers=controllers,
                       design_model=design_model, plant=plant, identification=ident, experiments=tuple(exps),
                       quick_experiments=tuple(dict.fromkeys(qnames)), source=source)


def _experiment(where: str, t, controllers, aismc_base, seed) -> ExperimentConfig:
    _keys(where, t, _EXP, required=("name", "reference", "duration_s", "window_s"))
    name = _str(f"{where}.name", t["name"])
    if not name or any(ch in name for ch in '/\\:*?"<>| ') or name.startswith("."):
        raise ConfigError(f"{where}.name must be a plain file-name-safe word like 'sine-10hz', got {name!r}")
    ref = _reference(f"{where}.reference", t["reference"])
    duration = _num(f"{where}.duration_s", t["duration_s"], positive=True, high=60.0)
    window = _num(f"{where}.window_s", t["window_s"], positive=True)
    if window > duration:
        raise ConfigError(f"{where}: window_s ({window:g} s) must not exceed duration_s ({duration:g} s)")
    axes = _axes(f"{where}.axes", t.get("axes", ["x"]))
    phase = {}
    if "phase_deg" in t:
        _keys(f"{where}.phase_deg", t["phase_deg"], AXES)
        for a, v in t["phase_deg"].items():
            if a not in axes:
                raise ConfigError(f"{where}.phase_deg gives a phase for axis {a!r}, which the experiment does not "
                                  f"drive (axes: {', '.join(axes)})")
            phase[a] = math.radians(_num(f"{where}.phase_deg.{a}", v))
        if phase and ref.kind != "sine":
            raise ConfigError(f"{where}.phase_deg only applies to 'sine' references, not {ref.kind!r}")
    ctrl = _controllers(f"{where}.controllers", t["controllers"]) if "controllers" in t else controllers
    aismc = _aismc(f"{where}.aismc", t.get("aismc", {}), aismc_base)
    realism = _realism_table(f"{where}.realism", t.get("realism", {}))
    quick = {}
    if "quick" in t:
        _keys(f"{where}.quick", t["quick"], _EXP_QUICK)
        q = t["quick"]
        qd = _num(f"{where}.quick.duration_s", q.get("duration_s", duration), positive=True, high=60.0)
        qw = _num(f"{where}.quick.window_s", q.get("window_s", min(window, qd)), positive=True)
        if qw > qd:
            raise ConfigError(f"{where}.quick: window_s ({qw:g} s) must not exceed duration_s ({qd:g} s)")
        quick = {"duration": qd, "window": qw}
    exp_seed = _int(f"{where}.seed", t["seed"], low=0, high=2**31 - 1) if "seed" in t else derived_seed(seed, name)
    return ExperimentConfig(name=name, reference=ref, duration=duration, window=window, axes=axes, phase=phase,
                            controllers=ctrl, aismc=aismc, realism=realism, seed=exp_seed, quick=quick)


# ------------------------------------------------------------------------------------------------
# the reachable band (METHOD §1.3 P4)
# ------------------------------------------------------------------------------------------------
def _static_x(p: StageParams, force: float) -> float:
    """solve k x + Psi(x) = force for x >= 0 (monotone for psi3, psi5 >= 0) by bisection"""
    if force <= 0:
        return 0.0
    lo, hi = 0.0, force / p.k
    f = lambda x: p.k * x + float(p.Psi(x)) - force  # noqa: E731
    if f(hi) < 0:  # softening polynomial: widen
        while f(hi) < 0 and hi < 1.0:
            hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def reachable_band(params: StageParams) -> tuple[float, float]:
    """(lowest, highest) displacement [m] the stage can hold in quasi-static operation.

    Bottom: the loop offset of P4 -- on the descending branch with the friction state saturated
    (z = -sigma0/sigma1), u = u_min leaves the platform at k x + Psi(x) = beta0 sigma0/sigma1 + g_u u_min.
    Top: the ascending branch (z = +sigma0/sigma1) at u = u_max.
    """
    zf = params.beta0 * params.z_sat if params.sigma1 > 0 else 0.0
    low = _static_x(params, zf + params.g_u * params.u_min)
    high = _static_x(params, params.g_u * params.u_max - zf)
    return low, high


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
    returns axis -> band [m]"""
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
