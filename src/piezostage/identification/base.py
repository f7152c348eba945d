"""The estimator interface: the base class of every identification family.

Every family (``hfm``, ``bouc-wen``, ``prandtl-ishlinskii``, ``linear``) is an :class:`Estimator`
in the scikit-learn style: ``__init__`` only stores its options, ``fit(u, y, *, dt)`` returns
``self`` and sets the learned attributes ending in ``_`` (``params_``, ``model_``, ``dead_time_``,
``offset_``, ``dynamics_``, ``noise_rms_``, ``metrics_``), ``predict(u)`` is a **free-run
simulation** from rest (never a one-step-ahead prediction: past outputs are not used) and
``score(u, y)`` is the fit percentage (higher is better).

Fitting is output-error least squares on the compiled simulator of the family:

1. the record is checked (one full input cycle at least), its period detected (exact repetition
   of the input), its start classified (at rest, or periodic steady state: then whole input
   periods are simulated first as a warm-up and a start-up transient of the output, if any, is
   excluded), the sensor noise estimated;
2. a data-driven initial guess (equation error on the measured output: static gain, loop width,
   resonance) gives the parameters and the input-output dead time (whole samples);
3. a global stage evaluates Latin-hypercube candidates around the guess and runs short local
   fits from the best few (multi-start), reproducible through ``seed``;
4. a bounded local stage (``scipy.optimize.least_squares``, trust-region reflective) polishes the
   best candidate; the dead time is then re-checked one sample either side;
5. full dynamics only: the dead time becomes a continuous parameter (fractions of a sample) and is
   polished together with the others, within one sample of the whole-sample optimum. An analogue
   I/O lag (amplifier and sensor low-pass filters) is usually a fraction of a sample; rounded to
   whole samples it would be absorbed as extra damping. The simulators delay the input exactly:
   a zero-order-hold input switches at the delayed instant (the RK4 step it falls in is split), a
   smooth input is phase-shifted (periodic records) or interpolated on the integration grid, so
   the residual is continuous in the dead time. Quasi-static (rate-independent) fits keep whole
   samples: there the fitted dead time is not a physical I/O lag but mostly absorbs the
   rate-dependent lag the rate-independent model lacks (on the P-885 record, whose latency is one
   sample, a linear gain fits several samples), and a quasi-static model never feeds a controller
   design. (Simulating a quasi-static model with a fractional dead time interpolates its input
   linearly between the samples.)

The output offset is a linear parameter and is projected out of every residual (variable
projection), so it never slows the search.

The shared pieces live in their own modules: :mod:`.analysis` (record analysis), :mod:`.problem`
(the fitting problem), :mod:`.optimise` (the multi-start optimiser), :mod:`.delay` and
:mod:`.upsample` (dead time and resampling), :mod:`.model` (the identified model and its JSON).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
from typing import ClassVar

import numpy as np

from .._threads import one_blas_thread
from .._validation import choice, finite_array, integer, real
from .._version import __version__
from ..errors import DataError, IdentificationError, ParameterError
from .analysis import DYNAMICS, band_limit, classify_start, detect_period, estimate_noise, fit_metrics, resolve_dynamics, \
    warm_periods
from .data import OUTPUT_UNITS, check_cycles
from .model import IdentifiedModel, simulate_problem
from .optimise import ParamSpec, optimise
from .problem import Problem

__all__ = ["Estimator", "decimate_record"]

#: the decimated input's 99.9 % band must stay below this fraction of the decimated Nyquist rate
DECIMATE_BAND = 0.4
#: the fewest samples a fit accepts, in all and per input period (a loop drawn by fewer has no shape)
MIN_FIT_SAMPLES = 32
MIN_PERIOD_SAMPLES = 8


def decimate_record(u, y, dt: float, dynamics: str, max_samples: int):
    """(u, y, dt, info) of a record longer than ``max_samples`` decimated to at most that many
    samples, for a rate-independent (quasi-static) model whose input's band allows it; an
    :class:`IdentificationError` that says why and what to do otherwise"""
    from scipy.signal import resample_poly

    n = u.size
    q = int(math.ceil(n / max_samples))
    fs = 1.0 / dt
    if dynamics == "full":
        raise IdentificationError(
            f"the record has {n} samples, more than max_samples = {max_samples}, and a full-dynamics model "
            f"needs the record's own rate ({fs:g} Hz) to show the stage's dynamics: fit a segment of at most "
            f"{max_samples} samples ({max_samples * dt:g} s), or raise max_samples (each evaluation simulates "
            "every sample)")
    fb = band_limit(u, dt)
    nyq = 0.5 * fs / q
    if fb > DECIMATE_BAND * nyq:
        raise IdentificationError(
            f"the record has {n} samples, more than max_samples = {max_samples}; decimating it by {q} (to "
            f"{fs / q:g} Hz) would cut its input's band ({fb:.4g} Hz > {DECIMATE_BAND:g} x {nyq:.4g} Hz): fit a "
            f"segment of at most {max_samples} samples, or raise max_samples")
    # the input keeps every q-th sample (a rate-independent model sees only the samples, and a periodic
    # input stays exactly periodic); the output is low-passed (zero-phase polyphase FIR) and decimated,
    # which averages its noise; both stay aligned in time
    ud = u[::q]
    yd = resample_poly(y, 1, q)[: ud.size]
    info = {"factor": q, "n_samples_fitted": int(ud.size), "fs_fitted_hz": fs / q,
            "statement": (f"decimated by {q}: {n} samples at {fs:g} Hz fitted as {ud.size} at {fs / q:g} Hz "
                          f"(input: every {q}th sample; output: zero-phase FIR low-pass; the input's 99.9 % "
                          f"band {fb:.4g} Hz is below {DECIMATE_BAND:g} of the decimated Nyquist rate, and the "
                          "quasi-static model is rate-independent)")}
    return np.ascontiguousarray(ud), np.ascontiguousarray(yd), dt * q, info


class Estimator:
    """Base class of the identification estimators (scikit-learn conventions, see module doc).

    Common options (stored unchanged by ``__init__``):

    * ``dynamics``: "auto", "full" or "quasi-static" (see :func:`resolve_dynamics`);
    * ``input_unit``: "V" (voltage-driven stage, DAC zero-order hold) or "N" (force input);
    * ``output_unit``: unit of predictions written by the CLI (the arrays are always in m);
    * ``max_dead_time``: largest dead time searched [s] (default 10 samples; 0 fixes it at 0);
    * ``u_limits``: (u_min, u_max) input limits for the model (default 0 to 7.5 V for voltage
      inputs, widened to the record's range when it exceeds them; unbounded for forces);
    * ``seed``: seed of the global stage; ``n_global``/``n_starts``: candidates evaluated and
      local fits started; ``max_nfev``: evaluations of the final local fit;
    * ``max_samples``: the most samples fitted (default 100 000). A longer record is decimated to
      at most that many (polyphase FIR, zero phase) when the model is rate-independent
      (quasi-static) and the input's band stays below 0.4 of the decimated Nyquist rate, and the
      model says so in its provenance; otherwise the fit is refused with a message;
    * ``creep``: number of creep lags (0: none; 3 to 4 cover the decades of a record), see
      :mod:`.creep`; their gains are fitted linearly with the offset. A periodic record that does
      not start at rest is then simulated from rest after the warm-up periods and compared sample by
      sample (a creeping output is not periodic);
    * ``creep_drive``: "displacement" (hysteresis on the input side, the lags act on its output) or
      "input" (a creep branch driven by the input, in parallel);
    * ``progress``: callable(fraction, message) or None.
    """

    family: ClassVar[str] = ""
    supports_full: ClassVar[bool] = True
    hold_default: ClassVar[dict] = {"V": "zoh", "N": "smooth"}

    def __init__(self, *, dynamics: str = "auto", input_unit: str = "V", output_unit: str = "m",
                 max_dead_time: float | None = None, u_limits=None, seed: int = 0, n_global: int = 24,
                 n_starts: int = 3, max_nfev: int = 200, max_samples: int = 100_000, creep: int = 0,
                 creep_drive: str = "displacement", progress=None):
        self.dynamics = dynamics
        self.input_unit = input_unit
        self.output_unit = output_unit
        self.max_dead_time = max_dead_time
        self.u_limits = u_limits
        self.seed = seed
        self.n_global = n_global
        self.n_starts = n_starts
        self.max_nfev = max_nfev
        self.max_samples = max_samples
        self.creep = creep
        self.creep_drive = creep_drive
        self.progress = progress

    # -- public API ------------------------------------------------------------------------------
    def get_params(self) -> dict:
        """the options given to ``__init__``"""
        import inspect

        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {n: getattr(self, n) for n in names}

    def fit(self, u, y, *, dt: float) -> "Estimator":
        """fit the family to the input ``u`` [V or N] and measured output ``y`` [m] sampled every
        ``dt`` [s]; returns ``self``"""
        u = np.ascontiguousarray(finite_array("u", u, ndim=1))
        y = np.ascontiguousarray(finite_array("y", y, ndim=1))
        dt = real("dt", dt, positive=True)
        if u.shape != y.shape:
            raise ParameterError(f"u and y must have the same length, got {u.size} and {y.size}")
        self._check_options()
        if u.size < MIN_FIT_SAMPLES:
            raise DataError(f"the record has {u.size} samples; identification needs at least {MIN_FIT_SAMPLES}")
        check_cycles(u, dt)
        dyn, why = resolve_dynamics(self.dynamics, u, dt)
        if dyn == "full" and not self.supports_full:
            if self.dynamics == "full":
                raise ParameterError(f"{self.family} is rate-independent: it has no full dynamics; use "
                                     "dynamics='quasi-static' (or 'auto')")
            dyn, why = "quasi-static", f"{self.family} is rate-independent (quasi-static only)"
        u_all, dt_all = u, dt
        decimation = None
        if u.size > self.max_samples:
            u, y, dt, decimation = decimate_record(u, y, dt, dyn, self.max_samples)
        period = detect_period(u)
        if period is not None and period < MIN_PERIOD_SAMPLES:
            raise DataError(f"the input repeats every {period} samples; a hysteresis loop needs at least "
                            f"{MIN_PERIOD_SAMPLES} samples per period (sample faster)")
        initial, skip = classify_start(u, y, period)
        n_warm = warm_periods(period, dyn) if initial == "periodic" else 0
        if initial == "periodic" and skip > 0 and y.size >= 3 * period:
            noise = estimate_noise(y[period:], period)  # the start-up transient is not noise
        elif initial == "periodic":
            noise = estimate_noise(y, period)
        else:  # from rest: the first periods are transients, use the third differences
            noise = estimate_noise(y)
        creep = None
        if self.creep:
            from .creep import creep_start, creep_taus, log_taus

            if self.creep == "log":
                creep = (log_taus(dt, u.size * dt), self.creep_drive, "log")
            else:
                creep = (creep_taus(self.creep, dt, u.size * dt), self.creep_drive, "lags")
            if initial == "periodic":
                # a creeping output is not periodic: compare sample by sample (see creep_start)
                initial, n_warm, skip = creep_start(skip, n_warm, period)
        prob = Problem(u, y, dt, period=period, initial=initial, skip=skip, n_warm=n_warm, creep=creep)
        prob.noise_rms = noise
        max_d = 10 if self.max_dead_time is None else int(round(real("max_dead_time", self.max_dead_time,
                                                                        nonnegative=True) / dt))
        self._prob = prob
        with one_blas_thread():  # many small least-squares problems: faster on one thread (_threads)
            model, fit_info = self._fit(prob, dyn, max_d)
        if creep is not None:  # the creep gains and the offset for the fitted family part
            if initial == "warm":
                prob, n_warm = self._creep_history(model, prob, n_warm)
                fit_info["creep_history_periods"] = n_warm
            x_h = self._simulate_problem(model, prob, model.dead_time_samples)
            off, gains, _ = prob.linear_part(x_h)
            model = dataclasses.replace(model, offset=off, creep_taus=creep[0], creep_gains=tuple(gains),
                                        creep_drive=self.creep_drive)
            fit_info["creep"] = {"drive": self.creep_drive, "time_constants_s": list(creep[0]),
                                 "statement": f"{len(creep[0])} first-order creep lags, time constants fixed "
                                              "(geometric, record length / 100 to 3 x record length), gains fitted "
                                              "linearly with the offset"}
        x_sim = self._simulate_problem(model, prob, model.dead_time_samples)
        y_full = prob.full_prediction(x_sim, model.offset)
        m_est = fit_metrics(y[skip:], y_full[skip:])
        if decimation is not None:
            fit_info["decimation"] = decimation
            m_est["decimated_by"] = decimation["factor"]
        hold = model.hold
        prov = {
            "identified": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "family": self.family,
            "dynamics": dyn,
            "dynamics_reason": why,
            "method": "output-error least squares on the compiled simulator (multi-start + bounded trust-region)",
            "initial_state": ("periodic steady state: " + f"{n_warm} input period(s) of {period} samples simulated first")
            if initial == "periodic" else (f"rest (zero state), then {n_warm} input period(s) of {period} samples "
                                           "before the record" if initial == "warm" else "rest (zero state)"),
            "period_samples": period,
            "skipped_startup_samples": skip,
            "n_samples": int(u_all.size),
            "fs_hz": 1.0 / dt_all,
            "hold": hold,
            "seed": self.seed,
            "options": {k: v for k, v in self.get_params().items() if k != "progress"},
            **fit_info,
        }
        prov["piezostage_version"] = __version__
        self.model_ = dataclasses.replace(model, noise_rms=noise, metrics={"estimation": m_est},
                                          provenance=prov)
        self.params_ = self.model_.params
        self.dead_time_ = self.model_.dead_time
        self.offset_ = self.model_.offset
        self.dynamics_ = dyn
        self.noise_rms_ = noise
        self.metrics_ = {"estimation": m_est}
        if decimation is not None:  # the free-run simulation of the whole record at its own rate
            self.y_fit_ = self.model_.simulate(u_all, dt=dt_all)
        else:
            self.y_fit_ = y_full
        del self._prob
        return self

    def _creep_history(self, model, prob: Problem, n_warm: int) -> tuple[Problem, int]:
        """a record that starts in periodic steady state: the input ran for an unknown time before
        it, which sets the creep's state. The number of input periods before the record is chosen
        from a geometric grid (``n_warm`` to 64 x ``n_warm``, at most the record's length x 8) by
        the residual of the fitted model with its creep gains and offset re-fitted. Returns the
        problem of the best history and its number of periods."""
        best = None
        k = n_warm
        while True:
            p = prob if k == n_warm else Problem(prob.u, prob.y, prob.dt, period=prob.period, initial="warm",
                                                  skip=prob.skip, n_warm=k, creep=prob.creep)
            p.noise_rms = prob.noise_rms
            _, _, r = p.linear_part(self._simulate_problem(model, p, model.dead_time_samples))
            c = float(r @ r)
            if best is None or c < best[0]:
                best = (c, p, k)
            k *= 2
            if k > 64 * n_warm or k * prob.period > 8 * prob.n:
                break
        return best[1], best[2]

    def predict(self, u, *, dt: float | None = None, x0=None) -> np.ndarray:
        """**free-run simulation** of the fitted model: the predicted output [m] for the input
        ``u`` from rest (or ``x0``); not a one-step-ahead prediction

        ``dt``: the input's sample period [s] (default the model's).
        """
        self._check_fitted()
        return self.model_.simulate(u, dt=dt, x0=x0)

    simulate = predict

    def score(self, u, y, *, dt: float | None = None) -> float:
        """fit percentage 100 (1 - |y - y_sim| / |y - mean(y)|) of the free-run simulation (higher
        is better; 100 is perfect)

        ``u`` the input and ``y`` the measured output of the record; ``dt`` its sample period [s] (default the model's).
        """
        y = finite_array("y", y, ndim=1)
        return fit_metrics(y, self.predict(u, dt=dt))["fit_percent"]

    # -- helpers for families ----------------------------------------------------------------------
    def _check_fitted(self):
        if not hasattr(self, "model_"):
            raise IdentificationError(f"this {type(self).__name__} is not fitted yet; call fit(u, y, dt=...) first")

    def _check_options(self):
        choice("dynamics", self.dynamics, DYNAMICS)
        choice("input_unit", self.input_unit, ("V", "N"))
        choice("output_unit", self.output_unit, tuple(OUTPUT_UNITS))
        integer("seed", self.seed, low=0)
        integer("n_global", self.n_global, low=0)
        integer("n_starts", self.n_starts, low=1)
        integer("max_nfev", self.max_nfev, low=1)
        integer("max_samples", self.max_samples, low=100)
        if self.creep != "log":
            integer("creep", self.creep, low=0, high=8)
        from .creep import DRIVES

        choice("creep_drive", self.creep_drive, DRIVES)

    def _limits(self, u) -> tuple[float | None, float | None, str]:
        if self.u_limits is not None:
            lo, hi = (None if v is None else real("u_limits", v) for v in self.u_limits)
            return lo, hi, "given"
        if self.input_unit == "N":
            return None, None, "force input: unbounded"
        lo, hi = 0.0, 7.5
        if u.min() < lo or u.max() > hi:
            return float(min(lo, u.min())), float(max(hi, u.max())), \
                "default 0 to 7.5 V widened to the record's input range"
        return lo, hi, "default 0 to 7.5 V"

    def _report(self, frac, msg):
        if self.progress is not None:
            self.progress(float(min(max(frac, 0.0), 1.0)), msg)

    def _base_model(self, prob, dyn, **kw) -> IdentifiedModel:
        lo, hi, why = self._limits(prob.u)
        return IdentifiedModel(family=self.family, params=None, dynamics=dyn, dt=prob.dt,
                               input_unit=self.input_unit, output_unit=self.output_unit, u_min=lo, u_max=hi,
                               hold=kw.pop("hold", self.hold_default[self.input_unit]), **kw)

    def _simulate_problem(self, model: IdentifiedModel, prob: Problem, delay: float) -> np.ndarray:
        """simulate ``model`` (offset excluded) on the problem's simulator input for a dead time of
        ``delay`` samples"""
        return simulate_problem(model, prob, delay)

    def _run_optimiser(self, specs, fun, *, label="", profile=None):
        return optimise(specs, fun, seed=self.seed, n_global=self.n_global, n_starts=self.n_starts,
                         spread=3.0, max_nfev=self.max_nfev,
                         progress=(lambda f, m: self._report(0.1 + 0.85 * f, m)) if self.progress else None,
                         label=label, profile=profile)

    def _floor_cost(self, prob: Problem, factor: float = 1.25) -> float:
        """the residual cost (sum of squares, as :meth:`Problem.residual`) of a fit at the noise floor:
        RMS ``factor`` times the estimated sensor noise (at least 1e-5 of the output's spread, the
        floor of a noise-free record)"""
        floor = max(factor * prob.noise_rms, 1e-5 * prob.scale)
        return float(prob.target.size) * floor * floor

    def _local_fit_with_delay(self, specs, resid, prob: Problem, d0: int, max_d: int, *, start: float | None = None,
                              max_nfev: int | None = None):
        """a bounded local least-squares fit from the current values of ``specs`` with the dead time
        [samples] a continuous parameter within one sample of ``d0`` (and within [0, ``max_d``]).
        ``resid(values, delay)`` -> residual; ``start``: the initial dead time (default ``d0``).
        Returns (values, delay, cost, info)."""
        max_nfev = self.max_nfev if max_nfev is None else max_nfev
        lo, hi = max(0.0, d0 - 1.0), min(float(max_d), d0 + 1.0)
        if not hi > lo:
            vals, cost, info = optimise(specs, lambda v: resid(v, float(d0)), seed=self.seed, n_global=0,
                                        n_starts=1, spread=3.0, max_nfev=max_nfev, x_scale=1.0)
            return vals, float(d0), cost, info
        n = len(specs)
        d_start = float(d0) if start is None else min(max(float(start), lo), hi)
        sp = list(specs) + [ParamSpec("dead_time", "samples", d_start, lo, hi, scale=1.0)]
        v, cost, info = optimise(sp, lambda v: resid(v[:n], v[n]), seed=self.seed, n_global=0, n_starts=1,
                                 spread=3.0, max_nfev=max_nfev, x_scale=1.0)
        delay = float(v[n])
        if abs(delay - round(delay)) < 1e-6:  # a whole number of samples (to 1e-6 sample)
            delay = float(round(delay))
        return np.asarray(v[:n]), delay, cost, info

    def _refine_dead_time(self, specs, vals, cost, resid, d_best: int, max_d: int):
        """the continuous dead time of a full-dynamics fit: a bounded least-squares polish of the
        parameters and the dead time [samples] together, started at the whole-sample optimum
        ``d_best`` (parameters ``vals``, ``cost``) with the dead time within one sample of it (and
        within [0, ``max_d``]). ``resid(values + [delay])`` -> residual. Returns (vals, delay
        [samples], cost, evaluations); the whole-sample optimum is kept if the polish is not better."""
        lo, hi = max(0.0, d_best - 1.0), min(float(max_d), d_best + 1.0)
        if not hi > lo:
            return vals, float(d_best), cost, 0
        for s, v in zip(specs, vals):
            s.value = float(v)
        sp = list(specs) + [ParamSpec("dead_time", "samples", float(d_best), lo, hi, scale=1.0)]
        v2, c2, inf = optimise(sp, resid, seed=self.seed, n_global=0, n_starts=1, spread=3.0,
                                max_nfev=self.max_nfev)
        if c2 <= cost:
            delay = float(v2[-1])
            if abs(delay - round(delay)) < 1e-6:  # a whole number of samples (to 1e-6 sample)
                delay = float(round(delay))
            return np.asarray(v2[:-1]), delay, c2, int(inf["n_evaluations"])
        return vals, float(d_best), cost, int(inf["n_evaluations"])

    # -- to implement -------------------------------------------------------------------------------
    def _fit(self, prob: Problem, dynamics: str, max_dead: int) -> tuple[IdentifiedModel, dict]:
        raise NotImplementedError

    @classmethod
    def simulate_params(cls, model: IdentifiedModel, u, dt, *, x0=None, periodic=False, prob=None, d=0,
                        frac=0.0, u_before=None) -> np.ndarray:
        """the model's output (offset excluded) for ``u``, the input already delayed by ``d`` whole
        samples; full-dynamics families apply the remaining ``frac`` of a sample themselves
        (``u_before``: the value held before u[0]; ``prob``: the fitting problem, whose cached
        fine-grid inputs are used). Quasi-static models get ``frac`` = 0 (see
        :func:`simulate_family`).

        ``dt`` [s] the sample period; ``x0`` the initial state (default rest); ``periodic``: ``u`` holds whole
        periods (steady-state start, band-limited interpolation).
        """
        raise NotImplementedError

    @classmethod
    def params_to_json(cls, model: IdentifiedModel) -> dict:
        """the family's parameters of ``model`` as a JSON-ready dict (the ``params`` of MODEL.json)"""
        raise NotImplementedError

    @classmethod
    def params_from_json(cls, d: dict, proto: IdentifiedModel):
        """the family's parameter object of the JSON dict ``d``, completing ``proto`` (the model read so far)"""
        raise NotImplementedError

    @classmethod
    def invariants(cls, model: IdentifiedModel) -> dict:
        """the identifiable combinations of the parameters of ``model`` (what the data determine), a dict"""
        return {}

    @classmethod
    def state_names(cls, model: IdentifiedModel) -> tuple[str, ...]:
        """the names of the simulated states of ``model``, in order"""
        return ()
