"""Trial-based iterative learning control (ILC) that modifies the reference of any closed loop (or
adds a voltage to its controller's output, ``ILCOptions.adds_to="u"``).

A trial plays the modified reference r + delta_j for ``periods`` periods; the error of the reading
against its target, e_j = S r - y over the periods after ``settle`` (averaged, one period), updates
the correction in the frequency domain of the period (harmonics f_k = k / period)::

    delta_{j+1} = Q (delta_j + gain L e_j)

* ``Q``: zero-phase low-pass 1 / (1 + (f / q_cutoff)^(2 q_order)) (robustness: nothing is learned
  where the model is not trusted; flat to 1 in the pass band, so no steady residual);
* ``L``: ``method="inverse"``: the regularised inverse conj(T) / (|T|^2 + regularization) of the
  closed loop's reference-to-reading response T (from the linearisation of the loop,
  :func:`closed_loop_response`, or any response a user measured); ``method="phase-lead"`` (model
  free): a lead of ``lead`` samples, L = exp(j 2 pi f lead / fs);
* ``model_update="secant"``: the response T used by the inverse is refined at each harmonic from the
  trials themselves: the measured change of the error over the change of the correction between two
  trials, T_k = -(E_j - E_{j-1}) / (delta_j - delta_{j-1}) (a secant, as in Kim & Zou's model-less
  inversion for piezo scanners), accepted only where that change stands ``snr`` times above the
  trial's own noise at that harmonic (estimated from the spread of its learning periods; the change
  the model predicts from the change of the correction must too), and within a trust region of the model (magnitude within a factor ``trust``, phase within 60 degrees); other
  harmonics keep the model. This learns what a linearisation misses (a resonance that moved, the
  large-signal hysteresis of a raster) without giving up the model where the data say nothing;
* ``S``: the sensor's known first-order lag (``sensor_bandwidth`` [Hz], a datasheet number; 0 = not
  given), so that the *true* displacement and not only the reading follows r.

The model's monotonic-convergence figure rho = max_k |Q_k (1 - gain L_k T_k)| (< 1: the error
of a linear loop shrinks every trial) is in :attr:`ILC.rho`, before any trial. The correction is
added to the reference, so the learning works on a loop whose controller the user cannot change (a
closed servo, through ``run_trial``), and on any piezostage controller.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .._validation import choice, integer, real
from ..errors import ParameterError
from .feedforward import ADDS_TO, Feedforward
from .periodic import reference_period
from .periodic import apply_response, first_order_lag, from_spectrum, harmonics, zero_phase_lowpass

__all__ = ["ILCOptions", "ILC", "LearningResult", "learn", "closed_loop_response", "settling_periods", "METHODS",
           "MODEL_UPDATES"]

METHODS = ("inverse", "phase-lead")
MODEL_UPDATES = ("fixed", "secant")
#: the phase trust region of a secant estimate around the model [rad]
_SECANT_PHASE = math.pi / 3


@dataclass(frozen=True, slots=True, kw_only=True)
class ILCOptions:
    """How to learn (see the module docstring)."""

    method: str = "inverse"
    """"inverse" (model based, needs a closed-loop response) or "phase-lead" (model free)"""
    gain: float = 0.5
    """learning gain (0, 2) [-]"""
    gain_min: float | None = None
    """decreasing gain: trial j learns with max(gain_min, gain / (j + 1)) (the corrections are
    averaged over the trials, so the sensor noise they carry falls as 1/j); None: constant gain"""
    q_cutoff: float = 300.0
    """Q-filter corner [Hz]"""
    q_order: int = 4
    """Q-filter order (the zero-phase gain falls as f^(-2 q_order))"""
    lead: float = 2.0
    """phase-lead: lead [samples]"""
    regularization: float = 1e-3
    """inverse: |T|^2 floor of the regularised inverse [-] (when the feedforward adds to the controller's
    output, whose T is in m/V: relative to the smallest |T|^2 of the model at the harmonics the Q-filter
    passes, DC excepted, so that every passed harmonic is inverted; a loop with integral action
    rejects a voltage at low frequency, and the feedforward must be large there)"""
    adds_to: str = "reference"
    """what the learned feedforward is added to: "reference" [m] (works on a closed servo too) or "u",
    the controller's output [V] (needs a target whose ``run_trial`` takes ``voltage=``, as TwinTrials;
    ``response`` then is the voltage-to-reading one, ``closed_loop_response(..., adds_to="u")``; a loop
    with integral action cancels a constant voltage, so the DC is left out of ``rho``). Suited to a
    linear loop (PID); a loop that estimates and cancels input disturbances (the AISMC's observer)
    fights an added voltage, and its linearisation does not tell how: learn on the reference there"""
    sensor_bandwidth: float = 0.0
    """known sensor corner [Hz] (0 = not given: the reading is taken for the displacement)"""
    model_update: str = "fixed"
    """inverse: "fixed" (the model's response throughout) or "secant" (refined from the trials; needs
    >= 2 learning periods per trial, whose spread gives the noise)"""
    snr: float = 4.0
    """secant: the trial-to-trial change of the error at a harmonic must exceed ``snr`` x its noise [-]"""
    trust: float = 4.0
    """secant: a measured response is accepted within a factor ``trust`` of the model's magnitude [-]"""
    periods: int = 3
    """periods per trial"""
    settle: int = 1
    """periods of each trial not used for learning (the loop settling from rest)"""

    def __post_init__(self):
        object.__setattr__(self, "method", choice("method", self.method, METHODS))
        object.__setattr__(self, "gain", real("gain", self.gain, positive=True, high=2.0))
        if self.gain_min is not None:
            object.__setattr__(self, "gain_min", real("gain_min", self.gain_min, positive=True, high=self.gain))
        object.__setattr__(self, "q_cutoff", real("q_cutoff", self.q_cutoff, positive=True))
        object.__setattr__(self, "q_order", integer("q_order", self.q_order, low=1, high=16))
        object.__setattr__(self, "lead", real("lead", self.lead, nonnegative=True, high=1000.0))
        object.__setattr__(self, "regularization", real("regularization", self.regularization, positive=True))
        object.__setattr__(self, "sensor_bandwidth", real("sensor_bandwidth", self.sensor_bandwidth, nonnegative=True))
        object.__setattr__(self, "periods", integer("periods", self.periods, low=1, high=1000))
        object.__setattr__(self, "settle", integer("settle", self.settle, low=0, high=self.periods - 1))
        object.__setattr__(self, "model_update", choice("model_update", self.model_update, MODEL_UPDATES))
        object.__setattr__(self, "adds_to", choice("adds_to", self.adds_to, ADDS_TO))
        object.__setattr__(self, "snr", real("snr", self.snr, positive=True))
        object.__setattr__(self, "trust", real("trust", self.trust, low=1.0))
        if self.model_update == "secant":
            if self.method != "inverse":
                raise ParameterError(f"model_update='secant' refines the inverse's model: needs method='inverse', got {self.method!r}")
            if self.periods - self.settle < 2:
                raise ParameterError("model_update='secant' needs >= 2 learning periods per trial (periods - settle), "
                                     f"got periods={self.periods}, settle={self.settle}")

    def to_dict(self) -> dict:
        return asdict(self)


def closed_loop_response(controller, model, *, axis: str = "x", y0: float | None = None, true: bool = False,
                         adds_to: str = "reference"):
    """the reference-to-reading response T(f) = P K_r / (1 + K P) of ``controller`` on ``model``
    (a Stage, StageParams or identified model), linearised about ``y0`` [m] (default 20 um), as a
    function of f [Hz] (the loop's sampled response, exact at any frequency); with ``adds_to="u"``
    the response from a voltage added to the controller's output to the reading, P / (1 + K P) [m/V]

    ``axis`` of a Stage; ``true``: linearise the twin's true plant instead of its nominal model.
    """
    from .feedforward import ADDS_TO

    adds_to = choice("adds_to", adds_to, ADDS_TO)
    from ..analysis import loop_analysis

    la = loop_analysis(controller, model, axis=axis, **({} if y0 is None else {"y0": y0}), true=true, n_points=200)
    fs = la.fs

    def T(f):
        # integral action puts a pole at z = 1: DC is taken as its limit from 1 mHz
        f = np.maximum(np.asarray(f, dtype=float), 1e-3)
        P = la.plant.discrete_response(f, fs)
        K = la.controller.frequency_response(f)
        Kr = la.controller.reference_response(f) if adds_to == "reference" else 1.0
        return P * Kr / (1.0 + K * P)

    return T


class ILC:
    """The learning law for one period ``r`` [m] at ``fs`` [Hz] (see the module docstring);
    ``response``: the closed loop's reference-to-reading response, a function of f [Hz] or an array
    at :attr:`f` (required by ``method="inverse"``; with phase-lead it gives :attr:`rho`).

    ``options``: the :class:`ILCOptions`.
    """

    def __init__(self, r, fs: float, options: ILCOptions = ILCOptions(), response=None):
        self.r = np.asarray(r, dtype=float)
        self.fs = real("fs", fs, positive=True)
        self.options = options
        self.n = self.r.shape[0]
        self.f = harmonics(self.n, self.fs)
        self.Q = zero_phase_lowpass(self.f, options.q_cutoff, options.q_order)
        self.S = first_order_lag(self.f, options.sensor_bandwidth)
        T = None
        if response is not None:
            T = np.asarray(response(self.f) if callable(response) else response, dtype=complex).ravel()
            if T.shape != self.f.shape or not np.all(np.isfinite(T)):
                raise ParameterError(f"response must be finite at the {self.f.size} harmonics of the period, got shape {T.shape}")
        self.T = T
        #: the model's response, kept for the secant's trust region
        self.T_model = T
        if options.method == "inverse":
            if T is None:
                raise ParameterError("method 'inverse' needs the closed loop's response (closed_loop_response(controller, "
                                     "model)); without a model use method='phase-lead'")
            self.L = self._inverse(T)
        else:
            self.L = options.gain * np.exp(2j * np.pi * self.f * options.lead / self.fs)
        self.trial = 0
        #: harmonics whose response the secant replaced so far
        self.updated = np.zeros(self.f.shape, dtype=bool)
        self._last = None
        #: target of the reading: the reference through the known sensor lag
        self.target = apply_response(self.r, self.S)

    @property
    def rho(self) -> float | None:
        """max_k |Q_k (1 - gain L_k T_k)| from the model (None without one); < 1: monotonic convergence"""
        if self.T is None:
            return None
        k = slice(None) if self.options.adds_to == "reference" else slice(1, None)   # see ILCOptions.adds_to
        return float(np.max(np.abs(self.Q * (1.0 - self.L * self.T))[k]))

    def gain_of(self, trial: int) -> float:
        """the learning gain of the update after trial ``trial`` (0 = the first)"""
        o = self.options
        return o.gain if o.gain_min is None else max(o.gain_min, o.gain / (trial + 1))

    def _inverse(self, T):
        o = self.options
        if o.adds_to == "reference":   # |T| is about 1 where the loop tracks
            floor = o.regularization
        else:                          # T in m/V: relative to its smallest size where Q learns (DC excepted)
            band = (self.Q >= 0.5) & (self.f > 0)
            floor = o.regularization * float(np.min(np.abs(self.T_model[band if band.any() else self.f > 0]) ** 2))
        return o.gain * np.conj(T) / (np.abs(T) ** 2 + floor)

    def update(self, delta, e, noise=None) -> np.ndarray:
        """the next correction from the current one and the trial's error e = target - y (one period) [m];
        each call is one trial further in the gain schedule

        ``delta``: the current correction (one period) [m]; ``noise``: the standard deviation of
        rfft(e) at each harmonic [m] (the trial's non-repetitive part; required by the secant update).
        """
        D0 = np.fft.rfft(np.asarray(delta, dtype=float))
        E = np.fft.rfft(np.asarray(e, dtype=float))
        if self.options.model_update == "secant":
            if noise is None:
                raise ParameterError("model_update='secant' needs the noise of the error at each harmonic (noise=)")
            noise = np.asarray(noise, dtype=float)
            if noise.shape != self.f.shape:
                raise ParameterError(f"noise must hold one value per harmonic ({self.f.size}), got shape {noise.shape}")
            self._secant(D0, E, noise)
        scale = self.gain_of(self.trial) / self.options.gain
        self.trial += 1
        D = D0 + scale * self.L * E
        return from_spectrum(self.Q * D, self.n)

    def _secant(self, D, E, noise):
        """replace T where the change since the last trial measures it (see the module docstring)"""
        if self._last is not None:
            Dp, Ep, noise_p = self._last
            dD, dE = D - Dp, E - Ep
            # both the measured change and the one the model predicts must stand above the noise (a change
            # of the correction that is itself noise measures nothing)
            sigma = np.maximum(np.hypot(noise, noise_p), 1e-300)
            snr = np.minimum(np.abs(dE), np.abs(self.T_model * dD)) / sigma
            ok = (snr > self.options.snr) & (np.abs(dD) > 0) & (self.Q > 1e-3)
            Tn = np.where(ok, -dE / np.where(ok, dD, 1.0), self.T)
            ratio = Tn / self.T_model
            ok &= (np.abs(ratio) < self.options.trust) & (np.abs(ratio) > 1.0 / self.options.trust)
            ok &= np.abs(np.angle(ratio)) < _SECANT_PHASE
            ok[0] = False   # DC: the loop's integral action makes it 1 whatever was measured
            if np.any(ok):
                self.T = np.where(ok, Tn, self.T)
                self.L = self._inverse(self.T)
                self.updated |= ok
        self._last = (D, E, noise)


@dataclass(frozen=True)
class LearningResult:
    """What :func:`learn` found: the last ``feedforward`` (and the ``best`` one, lowest error on the
    reading's target), the per-trial ``table`` (dicts: trial, e_rms and e_max on the true displacement
    (when the trial records it) and on the reading, per mille and nm, plus ``metrics``' own keys),
    the model's ``rho`` and the ``options``."""

    feedforward: Feedforward
    best: Feedforward
    table: list
    rho: float | None
    options: ILCOptions

    def column(self, key: str) -> np.ndarray:
        """the per-trial values of the table column ``key`` as an array"""
        return np.array([row.get(key, math.nan) for row in self.table], dtype=float)


def _stats(e, span, prefix):
    rms = math.sqrt(float(np.mean(e * e)))
    mx = float(np.max(np.abs(e)))
    return {f"{prefix}rms_permille": rms / span * 1e3, f"{prefix}rms_nm": rms * 1e9,
            f"{prefix}max_permille": mx / span * 1e3, f"{prefix}max_nm": mx * 1e9}


def learn(target, reference, *, trials: int = 10, options: ILCOptions = ILCOptions(), response=None,
          fs: float | None = None, period: float | None = None, metrics=None, callback=None,
          initial: Feedforward | None = None, name: str = "") -> LearningResult:
    """Learn a reference feedforward for ``reference`` on ``target`` in ``trials`` trials.

    ``target``: any object with ``run_trial(values, cycles=, unit="m") -> record`` (``record.y``
    the reading [m], optionally ``record.x`` the true displacement, ``record.fs``): the twin
    (:class:`TwinTrials`), a PI controller (:class:`piezostage.deploy.pi.PIStage`) or a user's own
    stage. ``fs`` [Hz]: the trial rate (default ``target.fs``). ``response``: see :class:`ILC`.
    ``metrics(t, r, x) -> dict``, if given, adds its figures of each trial's true displacement (or
    reading) to the table (e.g. a raster's image metrics, keys prefixed ``image_``). ``callback(row)``
    is called after each trial. Trial 0 is the loop without learning (or with ``initial``).

    ``options``: the :class:`ILCOptions`; ``period`` [s] of the reference (default its own);
    ``name``: a label for the result.
    """
    trials = integer("trials", trials, low=1, high=10_000)
    fs = real("fs", getattr(target, "fs", None) if fs is None else fs, positive=True)
    r = reference_period(reference, fs, period)
    ilc = ILC(r, fs, options, response)
    n, P, settle = ilc.n, options.periods, options.settle
    span = float(r.max() - r.min())
    if not span > 0:
        raise ParameterError("the reference is constant over its period: nothing to learn")
    delta = np.zeros(n) if initial is None else _checked_initial(initial, n, fs, options.adds_to)
    info = {"options": options.to_dict(), "rho": ilc.rho, "period_s": n / fs}
    table, best, best_err = [], None, math.inf
    for j in range(trials + 1):
        rec = _run(target, r, delta, P, options.adds_to)
        y = np.asarray(rec.y, dtype=float)
        if y.shape[0] != n * P or not np.all(np.isfinite(y)):
            raise ParameterError(f"trial {j}: the record holds {y.shape[0]} readings, expected {n * P} finite ones")
        ys = y[settle * n:].reshape(P - settle, n)
        row = {"trial": j}
        xs = getattr(rec, "x", None)
        rr = np.tile(r, P - settle)
        if xs is not None:
            row.update(_stats(np.asarray(xs, dtype=float)[settle * n:] - rr, span, "e_"))
        row.update(_stats(ys.ravel() - rr, span, "e_measured_"))
        e = ilc.target - ys.mean(axis=0)
        row.update(_stats(e, span, "e_target_"))
        noise = _harmonic_noise(ys) if ys.shape[0] >= 2 else None
        if metrics is not None:
            t = np.arange(n * (P - settle)) / fs
            sig = np.asarray(xs if xs is not None else y, dtype=float)[settle * n:]
            row.update({f"image_{k}": v for k, v in metrics(t, rr, sig).items()})
        table.append(row)
        ff = Feedforward(values=delta, fs=fs, adds_to=options.adds_to, reference=name, info=dict(info, trials=j))
        if row["e_target_rms_nm"] < best_err:
            best, best_err = ff, row["e_target_rms_nm"]
        if callback is not None:
            callback(row)
        if j < trials:
            delta = ilc.update(delta, e, noise)
    return LearningResult(feedforward=ff, best=best, table=table, rho=ilc.rho, options=options)


def settling_periods(target, reference, *, max_periods: int = 40, tolerance: float = 0.5, fs: float | None = None,
                     period: float | None = None) -> int:
    """The periods a trial should let the loop settle from rest before it learns (``ILCOptions.settle``):
    one trial of ``max_periods`` periods of ``reference`` on ``target`` (as in :func:`learn`), and the
    first period from which on every period's reading differs from the periodic steady state (the mean
    of the last quarter of the periods, at least 2) by no more than the noise and ``tolerance`` x the
    noise (RMS over the period; the noise is the spread of the last quarter's periods about their mean).

    A loop with slow states (an integrator, an adaptive estimate) settles over many periods; a transient
    left in the learning periods is not repetitive from period to period and limits what is learned.
    Raises :class:`ParameterError` if the loop has not settled before the last quarter.
    ``fs`` [Hz], ``period`` [s]: as in :func:`learn`.
    """
    max_periods = integer("max_periods", max_periods, low=8, high=10_000)
    tolerance = real("tolerance", tolerance, positive=True)
    fs = real("fs", getattr(target, "fs", None) if fs is None else fs, positive=True)
    r = reference_period(reference, fs, period)
    n = r.shape[0]
    y = np.asarray(target.run_trial(r, cycles=max_periods, unit="m").y, dtype=float)
    if y.shape[0] != n * max_periods or not np.all(np.isfinite(y)):
        raise ParameterError(f"the record holds {y.shape[0]} readings, expected {n * max_periods} finite ones")
    ys = y.reshape(max_periods, n)
    q = max(2, max_periods // 4)
    tail = ys[-q:]
    mean = tail.mean(axis=0)
    noise2 = float(np.mean((tail - mean) ** 2)) * q / (q - 1)   # one period's non-repetitive part
    d2 = np.mean((ys - mean) ** 2, axis=1)
    bound = noise2 * (1.0 + 1.0 / q + tolerance ** 2)
    above = np.nonzero(d2[: max_periods - q] > bound)[0]
    first = 0 if above.size == 0 else int(above[-1]) + 1
    if first >= max_periods - q:
        raise ParameterError(f"the loop has not settled within {max_periods - q} periods of {n / fs:g} s: "
                             "give a larger max_periods")
    return first


def _harmonic_noise(ys, width: int = 8) -> np.ndarray:
    """the standard deviation of the rfft of the mean of the periods ``ys`` (n_periods, n) at each
    harmonic: their spread about the mean, pooled over +-``width`` neighbouring harmonics (the
    non-repetitive part is broadband; a single harmonic's spread over a few periods is too noisy)"""
    Y = np.fft.rfft(ys, axis=1)
    p = ys.shape[0]
    var = np.sum(np.abs(Y - Y.mean(axis=0)) ** 2, axis=0) / ((p - 1) * p)
    w = np.ones(2 * width + 1)
    pooled = np.convolve(var, w, mode="same") / np.convolve(np.ones_like(var), w, mode="same")
    return np.sqrt(pooled)


def _run(target, r, delta, cycles, adds_to):
    """one trial: the reference plus the correction, or the reference and the correction as a voltage"""
    if adds_to == "reference":
        return target.run_trial(r + delta, cycles=cycles, unit="m")
    try:
        return target.run_trial(r, cycles=cycles, unit="m", voltage=delta)
    except TypeError as exc:
        if "voltage" not in str(exc):
            raise
        raise ParameterError(f"a feedforward on the controller's output (adds_to='u') needs a target whose run_trial takes "
                             f"voltage= (TwinTrials); {type(target).__name__} does not: learn on the reference") from None


def _checked_initial(ff: Feedforward, n: int, fs: float, adds_to: str) -> np.ndarray:
    if ff.adds_to != adds_to:
        raise ParameterError(f"the initial feedforward adds to {ff.adds_to!r}, the learning to {adds_to!r}")
    if ff.n != n or abs(ff.fs - fs) > 1e-9 * fs:
        raise ParameterError(f"the initial feedforward has {ff.n} samples at {ff.fs:g} Hz; this reference needs {n} at {fs:g} Hz")
    return np.array(ff.values)
