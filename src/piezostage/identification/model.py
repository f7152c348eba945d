"""The identified model: parameters of one family, dead time, offset, units; JSON; simulation.

:class:`IdentifiedModel` is what every estimator returns (``est.model_``) and what
``piezostage identify`` writes (MODEL.json, :meth:`IdentifiedModel.save` / :func:`load_model`).
It knows its family by name and asks the family's estimator class (found in the registry,
:mod:`._registry`) for the family-specific parts: simulation, parameters as JSON, invariants,
state names. :func:`evaluate_model` scores a model on a record the way fitting does.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validation import choice, finite_array, real
from ..errors import DataError, ParameterError, SimulationError
from ..io import write_json
from ._registry import FAMILIES, family_class
from .analysis import classify_start, detect_period, fit_metrics, warm_periods
from .delay import delay_input, frac_delay_samples, split_delay
from .problem import Problem

__all__ = ["IdentifiedModel", "load_model", "evaluate_model", "simulate_family", "simulate_problem",
           "MODEL_FORMAT", "MODEL_VERSION"]

MODEL_FORMAT = "piezostage-identified-model"
MODEL_VERSION = 1


@dataclass(frozen=True)
class IdentifiedModel:
    """A model identified from a voltage (or force) / displacement record.

    ``params`` is the family's parameter object: a :class:`~piezostage.models.StageParams` for
    ``hfm`` and ``linear`` (usable by the controller design), a
    :class:`~piezostage.models.hysteresis.BoucWenOscillatorParams` for ``bouc-wen`` (with
    ``input_gain`` [N per input unit]) and a :class:`~piezostage.models.hysteresis.PrandtlIshlinskii`
    operator (input unit -> m) for ``prandtl-ishlinskii``.

    ``input_unit``: "V" or "N"; ``metrics``: fit metrics per record; ``provenance``: how it was identified.
    """

    family: str
    params: object
    dynamics: str
    """"full" (mass-spring-damper + hysteresis) or "quasi-static" (rate-independent)"""
    dt: float
    """sampling period of the identification record [s]"""
    dead_time: float = 0.0
    """input-output dead time [s]: the model's input is the given (held or smooth) input delayed by
    this time. Fitted continuously (fractions of a sample) for full dynamics; whole samples of
    ``dt`` for quasi-static models"""
    offset: float = 0.0
    """output offset [m]: measured = model displacement + offset"""
    input_unit: str = "V"
    output_unit: str = "m"
    """unit of the output column of the record, used for predictions"""
    u_min: float | None = 0.0
    """lowest input [input unit] (None: unbounded)"""
    u_max: float | None = 7.5
    """highest input [input unit] (None: unbounded)"""
    noise_rms: float = 0.0
    """sensor-noise RMS estimated from the record [m]"""
    input_gain: float = 1.0
    """force per input unit [N/V] (bouc-wen; 1 for force inputs)"""
    hold: str = "zoh"
    """inter-sample input: "zoh" (DAC hold) or "smooth" (band-limited interpolation)"""
    substeps: int = 10
    """integration steps per sample (full dynamics)"""
    creep_taus: tuple = ()
    """time constants [s] of the creep lags (empty: no creep), see :mod:`.creep`"""
    creep_gains: tuple = ()
    """gains of the creep lags ([-] for ``creep_drive`` "displacement", [m per input unit] for "input")"""
    creep_drive: str = "displacement"
    """what drives the creep lags: the family's output ("displacement") or the input ("input")"""
    input_play: tuple = ()
    """input-side hysteresis: ((radius [input unit], weight [-]), ...) of the play operators the input
    passes before the family's dynamics (empty: none), see :mod:`.input_play`"""
    metrics: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        choice("family", self.family, FAMILIES)
        choice("dynamics", self.dynamics, ("full", "quasi-static"))
        real("dt", self.dt, positive=True)
        real("dead_time", self.dead_time, nonnegative=True)
        real("offset", self.offset)
        from .creep import DRIVES

        choice("creep_drive", self.creep_drive, DRIVES)
        if len(self.creep_taus) != len(self.creep_gains):
            raise ParameterError(f"creep_taus and creep_gains must have the same length, got "
                                 f"{len(self.creep_taus)} and {len(self.creep_gains)}")
        object.__setattr__(self, "creep_taus", tuple(float(t) for t in self.creep_taus))
        object.__setattr__(self, "creep_gains", tuple(float(g) for g in self.creep_gains))
        from .input_play import check_input_play

        object.__setattr__(self, "input_play", check_input_play(self.input_play))

    @property
    def dead_time_samples(self) -> float:
        """dead time in samples of ``dt`` (not necessarily whole)"""
        return float(self.dead_time / self.dt)

    @property
    def state_names(self) -> tuple[str, ...]:
        """names (with units) of the state accepted as ``x0`` by :meth:`simulate`"""
        return family_class(self.family).state_names(self)

    def simulate(self, u, *, dt: float | None = None, x0=None, periodic: bool = False) -> np.ndarray:
        """free-run simulation: the predicted output [m] (offset included) for the input ``u``
        [input unit] sampled at ``dt`` (default: the identification rate), from rest unless ``x0``
        (see :attr:`state_names`) is given. The dead time delays the input (held at u[0] before),
        by any time, not only whole samples: a zero-order-hold input switches ``dead_time`` after
        each sampling instant, a smooth input is interpolated at the delayed times, and a
        quasi-static model sees the input interpolated linearly between the samples, as in fitting.
        ``periodic``: ``u`` holds whole periods (band-limited FFT interpolation between samples for
        smooth-hold models; otherwise windowed sinc; the delay wraps around)."""
        u = np.ascontiguousarray(finite_array("u", u, ndim=1))
        if u.size < 2:
            raise ParameterError(f"u needs at least 2 samples, got {u.size}")
        dt = self.dt if dt is None else real("dt", dt, positive=True)
        names = self.state_names
        if x0 is not None:
            x0 = finite_array("x0", x0, ndim=1)
            if x0.size != len(names):
                raise ParameterError(f"x0 must have {len(names)} entries ({', '.join(names)}), got {x0.size}")
        ud, d, f, before = delay_input(u, self.dead_time / dt, periodic=bool(periodic))
        x = simulate_family(self, ud, dt, d=d, frac=f, u_before=before, x0=x0, periodic=bool(periodic))
        x = x + self.creep(x, u, dt)
        if not np.all(np.isfinite(x)):
            raise SimulationError("the model's simulation became non-finite; is the input within the identified range?")
        return x + self.offset

    predict = simulate

    def creep(self, x_h, u, dt: float | None = None) -> np.ndarray:
        """the creep term [m] added to the family's displacement ``x_h`` [m] for the (undelayed)
        input ``u``, both sampled every ``dt`` [s], from rest (zeros if the model has no creep)"""
        from .creep import creep_output

        if not self.creep_taus:
            return np.zeros(np.shape(x_h))
        return creep_output(self.creep_drive, self.creep_taus, self.creep_gains, x_h, u,
                            self.dt if dt is None else dt)

    def parameters(self) -> dict[str, dict]:
        """the parameters with units: name -> {"value", "unit"}"""
        return family_class(self.family).params_to_json(self)

    def invariants(self) -> dict[str, float]:
        """the identifiable combinations (issue #3) of this model"""
        return family_class(self.family).invariants(self)

    def to_dict(self) -> dict:
        out = {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "family": self.family,
            "dynamics": self.dynamics,
            "parameters": self.parameters(),
            "invariants": self.invariants(),
            "dead_time_s": self.dead_time,
            "dead_time_samples": self.dead_time_samples,
            "offset_m": self.offset,
            "input_unit": self.input_unit,
            "output_unit": self.output_unit,
            "input_limits": {"u_min": self.u_min, "u_max": self.u_max, "unit": self.input_unit},
            "noise_rms_m": self.noise_rms,
            "input_gain": self.input_gain,
            "hold": self.hold,
            "substeps": self.substeps,
            "creep": self._creep_json(),
            "input_play": self._play_json(),
            "dt_s": self.dt,
            "state_names": list(self.state_names),
            "metrics": self.metrics,
            "provenance": self.provenance,
        }
        return out

    def _creep_json(self) -> dict | None:
        if not self.creep_taus:
            return None
        from .creep import GAIN_UNITS

        return {"drive": self.creep_drive, "time_constants_s": list(self.creep_taus), "gains": list(self.creep_gains),
                "gain_unit": GAIN_UNITS[self.creep_drive].format(unit=self.input_unit)}

    def _play_json(self) -> dict | None:
        if not self.input_play:
            return None
        return {"radii": [r for r, _ in self.input_play], "radius_unit": self.input_unit,
                "weights": [w for _, w in self.input_play], "weight_unit": "-",
                "structure": "w = (1 - sum w_i) u + sum w_i play_{r_i}[u] before the dynamics"}

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "model") -> "IdentifiedModel":
        """the model of the dict ``d`` (what :meth:`to_dict` wrote); ``source`` names it in error messages"""
        if not isinstance(d, dict) or d.get("format") != MODEL_FORMAT:
            raise DataError(f"{source}: not a piezostage model file (missing \"format\": \"{MODEL_FORMAT}\")")
        if d.get("version") != MODEL_VERSION:
            raise DataError(f"{source}: model file version {d.get('version')!r} is not supported (expected {MODEL_VERSION})")
        try:
            family = d["family"]
            if family not in FAMILIES:
                raise DataError(f"{source}: unknown model family {family!r}; known: {', '.join(FAMILIES)}")
            fam = family_class(family)
            lim = d.get("input_limits", {})
            proto = cls(family=family, params=None, dynamics=d["dynamics"], dt=float(d["dt_s"]),
                        dead_time=float(d["dead_time_s"]), offset=float(d["offset_m"]),
                        input_unit=d["input_unit"], output_unit=d["output_unit"], u_min=lim.get("u_min"),
                        u_max=lim.get("u_max"), noise_rms=float(d["noise_rms_m"]),
                        input_gain=float(d.get("input_gain", 1.0)), hold=d.get("hold", "zoh"),
                        substeps=int(d.get("substeps", 10)), **_creep_fields(d.get("creep")),
                        input_play=_play_fields(d.get("input_play")), metrics=dict(d.get("metrics", {})),
                        provenance=dict(d.get("provenance", {})))
            params = fam.params_from_json(d["parameters"], proto)
        except DataError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            what = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
            raise DataError(f"{source}: corrupt model file ({what})") from None
        return dataclasses.replace(proto, params=params)

    def save(self, path) -> Path:
        """write the model as JSON, atomically (complete or not at all)

        ``path``: the JSON file.
        """
        return write_json(path, self.to_dict())


def _creep_fields(c) -> dict:
    """IdentifiedModel fields of a MODEL.json ``creep`` block (None: no creep)"""
    if c is None:
        return {}
    return {"creep_drive": c["drive"], "creep_taus": tuple(float(t) for t in c["time_constants_s"]),
            "creep_gains": tuple(float(g) for g in c["gains"])}


def _play_fields(c) -> tuple:
    """``IdentifiedModel.input_play`` of a MODEL.json ``input_play`` block (None: none)"""
    if c is None:
        return ()
    return tuple((float(r), float(w)) for r, w in zip(c["radii"], c["weights"], strict=True))


def evaluate_model(model: IdentifiedModel, u, y, *, dt: float) -> tuple[dict, np.ndarray]:
    """fit metrics of ``model`` on a record, simulated as in fitting: from rest, or in periodic
    steady state (input periods simulated first) when the record's input repeats and does not
    start at rest; a start-up transient of the output is excluded. Returns (metrics, y_pred).

    ``u``, ``y``: the record's input and output; ``dt`` [s] its sample period.
    """
    u = np.ascontiguousarray(finite_array("u", u, ndim=1))
    y = np.ascontiguousarray(finite_array("y", y, ndim=1))
    dt = real("dt", dt, positive=True)
    if u.shape != y.shape:
        raise ParameterError(f"u and y must have the same length, got {u.size} and {y.size}")
    period = detect_period(u)
    initial, skip = classify_start(u, y, period)
    n_warm = warm_periods(period, model.dynamics) if initial == "periodic" else 0
    if initial == "periodic" and model.creep_taus:  # a creeping output is not periodic (see Estimator.fit)
        from .creep import creep_start

        initial, n_warm, skip = creep_start(skip, n_warm, period)
    prob = Problem(u, y, dt, period=period, initial=initial, skip=skip, n_warm=n_warm)
    x = simulate_problem(model, prob, model.dead_time / dt)
    yp = prob.full_prediction(x, model.offset)
    m = fit_metrics(y[skip:], yp[skip:])
    m["initial_state"] = initial
    m["skipped_startup_samples"] = int(skip)
    return m, yp


def simulate_family(model: IdentifiedModel, ui: np.ndarray, dt: float, *, d: int, frac: float, u_before: float,
                    x0=None, periodic: bool = False, prob: Problem | None = None) -> np.ndarray:
    """the model's output (offset excluded) for ``ui``, the input delayed by ``d`` whole samples,
    plus ``frac`` of a sample: full dynamics delay the held (or smooth) input in continuous time;
    quasi-static models, which see the input only at the samples, interpolate it linearly"""
    fam = family_class(model.family)
    if model.input_play:  # input-side hysteresis: rate-independent, exact on the held samples
        from .input_play import play_input

        ui, u_before = play_input(ui, u_before, model.input_play, periodic=periodic)
    if model.dynamics == "quasi-static":
        return fam.simulate_params(model, frac_delay_samples(ui, frac, u_before), dt, x0=x0, periodic=periodic,
                                   prob=prob, d=d)
    return fam.simulate_params(model, ui, dt, x0=x0, periodic=periodic, prob=prob, d=d, frac=frac,
                               u_before=u_before)


def simulate_problem(model: IdentifiedModel, prob: Problem, delay: float) -> np.ndarray:
    """simulate ``model`` (offset excluded) on a problem's simulator input, dead time ``delay`` [samples]"""
    d, f = split_delay(delay)
    x = simulate_family(model, prob.sim_input(d), prob.dt, d=d, frac=f, u_before=prob.held_before(d),
                        periodic=prob.periodic, prob=prob)
    return x + model.creep(x, prob.sim_input(0), prob.dt)


def load_model(path) -> IdentifiedModel:
    """read a model written by :meth:`IdentifiedModel.save`; a clear :class:`DataError` otherwise

    ``path``: the JSON file.
    """
    p = Path(path)
    if not p.exists():
        raise DataError(f"model file {str(p)!r} does not exist")
    if p.is_dir():
        raise DataError(f"{p}: is a folder, not a model file")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise DataError(f"{p}: corrupt model file (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise DataError(f"{p}: corrupt model file (invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    return IdentifiedModel.from_dict(d, source=str(p))
