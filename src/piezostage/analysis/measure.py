"""The loop measured the way one measures a real loop: a small multisine injected, the frequency
responses estimated from the recorded signals (issue 13, item 3).

This module is the experiment and its estimate, with no loop of its own: :func:`loop_experiment` ->
:class:`LoopExperiment` (the controller to run, with the injection, and the sampled reference) and
:func:`loop_measurement` (the recorded y and u -> :class:`LoopMeasurement`).
:func:`piezostage.deploy.measure_loop` runs the experiment through the real-time loop
(:class:`~piezostage.deploy.loop.RealTimeLoop`): in lockstep against the digital twin, or paced against
any :class:`~piezostage.deploy.base.StageInterface` (real hardware: the same code). The reference
ramps smoothly to the operating position y0 (a C2 quintic), holds it while the loop settles, and
then a periodic multisine d is injected:

* ``injection="input"`` (default): at the plant input, u_k = C(y, r)_k + d_k, the classic
  broken-loop measurement. With the injection as the instrument (it is the only signal that is
  uncorrelated with the sensor noise fed back through the loop), per excited line and averaged
  over the periods::

      S_i = U / D,   L = -U_c / U = -(U_c / D) / (U / D),   T_i = -U_c / D = L S_i

  where U_c is the controller's own output and U the voltage written. This gives the loop gain of
  any controller, linear or not, about the operating point: for the nonlinear AISMC the small
  injection keeps the sliding variable inside the boundary layer, where the controller is linear.
* ``injection="reference"``: r = y0 + d [m]; the reference-to-output response T_r = Y/D and the
  error response S_r = (D - Y)/D. For a one-degree-of-freedom controller (no feedforward) these
  are the loop's T and S and L = T_r/S_r; with feedforward they describe tracking, not the loop.

The margins of the measured L use :func:`~piezostage.analysis.margins.loop_margins` on the
excited lines (interpolated between them), the same procedure as for the linearisation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validation import choice, integer, real
from ..errors import ParameterError
from ..signals.broadband import multisine
from ..signals.library import Step
from .frf import excited_lines, periodic_spectra
from .margins import Margins, loop_margins

__all__ = ["LoopMeasurement", "LoopExperiment", "loop_experiment", "loop_measurement", "InjectedController"]


class InjectedController:
    """A controller with a signal added to its output: ``step()`` returns ``inner.step() + d[k]``
    (k counts the periods since ``reset()``; after the last sample, d = 0). The controller
    protocol, so it runs in a real-time loop (:class:`~piezostage.deploy.loop.RealTimeLoop`) like any other.

    ``inner``: the wrapped controller; ``d``: the added signal [V], one sample per period."""

    def __init__(self, inner, d):
        self.inner = inner
        self.dt = inner.dt
        self.kind = getattr(inner, "kind", "controller")
        self._d = np.asarray(d, dtype=float).tolist()
        self._n = len(self._d)
        self._k = 0

    def reset(self) -> None:
        self.inner.reset()
        self._k = 0

    def step(self, y, r, r_dot=None, r_ddot=None) -> float:
        """one period of the wrapped controller with the injection added: ``y`` [m], ``r`` [m], ``r_dot``,
        ``r_ddot`` as in :meth:`Controller.step`
        """
        u = self.inner.step(y, r, r_dot, r_ddot)
        k = self._k
        self._k = k + 1
        return u + self._d[k] if k < self._n else u


@dataclass(frozen=True)
class LoopMeasurement:
    """A measured loop: ``f`` [Hz] the excited lines, complex ``L``, ``S``, ``T`` there, ``snr``
    the per-line signal-to-noise power ratio of the estimate of L (|L|^2 / var L, the noise
    variances from the non-excited bins), :class:`Margins` of the measured L (on the lines with
    snr >= ``min_snr``), and the recording.

    ``margins`` of the measured L; ``injection`` point ("input" or "output"); ``y0`` [m] operating
    point; ``amplitude`` of the injected multisine; ``n_periods`` of ``period`` [s] averaged at ``fs``
    [Hz]; ``record`` the raw signals; ``notes`` on what was done.
    """

    f: np.ndarray
    L: np.ndarray
    S: np.ndarray
    T: np.ndarray
    snr: np.ndarray
    margins: Margins
    injection: str
    y0: float
    amplitude: float
    n_periods: int
    period: float
    fs: float
    min_snr: float = 10.0
    """lines below this SNR are left out of the margins"""
    record: dict = field(default_factory=dict)
    notes: tuple = ()

    def summary(self) -> dict:
        m = self.margins.as_dict()
        m.update(injection=self.injection, y0_m=self.y0, amplitude=self.amplitude, n_periods=self.n_periods,
                 period_s=self.period, lines=int(self.f.size), median_snr=float(np.median(self.snr)))
        return m


@dataclass(frozen=True)
class LoopExperiment:
    """The loop-measurement experiment of :func:`loop_experiment`: run ``controller`` (the injection added,
    for ``injection="input"``) against the plant on ``reference`` for ``n`` samples at ``fs``, then hand the
    record to :func:`loop_measurement`."""

    controller: object
    """the controller to run (an :class:`InjectedController` for input injection)"""
    reference: np.ndarray
    """(n, 3) reference r, r_dot, r_ddot per sample [m, m/s, m/s^2] (NaN = derived by the controller)"""
    fs: float
    """sampling rate [Hz]"""
    d: np.ndarray
    """(n,) the injected multisine (zero before ``start - n_transient periods``) [V or m]"""
    start: int
    """first sample of the periods averaged"""
    P: int
    """samples per multisine period"""
    n_periods: int
    """periods averaged"""
    injection: str
    """where the multisine enters: "input" or "reference" """
    y0: float
    """operating position [m]"""
    amplitude: float
    """RMS of the injected multisine [V or m]"""
    period: float
    """multisine period [s]"""
    min_snr: float
    """lines below this SNR are left out of the margins"""

    @property
    def n(self) -> int:
        """number of samples of the run"""
        return int(self.d.size)


def loop_experiment(controller, *, y0: float = 20e-6, injection: str = "input", amplitude: float | None = None,
                    f_min: float = 5.0, f_max: float | None = None, period: float = 0.4, n_periods: int = 5,
                    n_transient: int = 1, ramp: float = 0.02, lines: str = "random-odd", settle: float = 0.2,
                    erase: float = 5e-6, erase_frequency: float = 40.0, seed: int = 0,
                    min_snr: float = 10.0) -> LoopExperiment:
    """The experiment that measures the loop of ``controller`` about the position ``y0`` [m]:
    :class:`LoopExperiment` (run it in a loop, then :func:`loop_measurement`; both in
    :func:`piezostage.deploy.measure_loop`).

    Parameters
    ----------
    controller : Controller
        any controller (``dt``, ``reset()``, ``step()``).
    y0 : float
        operating position [m].
    injection : {"input", "reference"}
        where the multisine enters (see the module docstring).
    amplitude : float or None
        RMS of the injected multisine: [V] at the input (default 5 mV), [m] at the reference
        (default 200 nm: the controller's response to it must stand above the DAC's steps).
    f_min, f_max : float
        band of the multisine [Hz] (default f_max: 0.4 fs).
    period : float
        multisine period [s] (line spacing 1/period; rounded to whole samples).
    lines : {"random-odd", "odd", "all"}
        excited lines of the multisine. With "random-odd" (default) the even lines and one odd line
        in three are left out: the response there is the nonlinear distortion of the loop (the
        hysteresis), whose local level is counted with the noise in each line's SNR, so that lines
        where the distortion swamps the linear response (e.g. |S| far below the injection) are
        flagged; "all" has the densest lines but no distortion estimate.
    n_periods, n_transient : int
        periods averaged (>= 3: the transient under each line is then estimated and removed), and
        periods discarded before them.
    ramp, settle : float
        duration of the reference ramp to y0 and of the hold before the injection [s].
    erase, erase_frequency : float
        amplitude [m] and frequency [Hz] of the hysteresis erasure during ``settle``: the reference
        oscillates about y0 with an amplitude falling to zero, which centres the hysteresis state
        at the operating point (otherwise it relaxes during the measurement and its drift leaks
        into every line); 0 = off.
    seed : int
        seed of the multisine's random-odd line choice (and of the twin's sensor noise in
        :func:`~piezostage.deploy.measure_loop`).
    min_snr : float
        lines whose loop-gain estimate has a lower signal-to-noise power ratio are left out of the
        margins (they stay in the result).
    """

    injection = choice("injection", injection, ("input", "reference"))
    y0 = real("y0", y0)
    fs = 1.0 / controller.dt
    period = real("period", period, positive=True)
    P = int(round(period * fs))
    period = P / fs
    n_periods = integer("n_periods", n_periods, low=2, high=10_000)
    min_snr = real("min_snr", min_snr, nonnegative=True)
    n_transient = integer("n_transient", n_transient, low=0, high=10_000)
    ramp = real("ramp", ramp, nonnegative=True)
    settle = real("settle", settle, nonnegative=True)
    erase = real("erase", erase, nonnegative=True)
    erase_frequency = real("erase_frequency", erase_frequency, positive=True)
    if erase > 0 and settle <= 0:
        raise ParameterError("erase > 0 needs settle > 0 (the erasure runs during the settling time)")
    if amplitude is None:
        amplitude = 5e-3 if injection == "input" else 200e-9
    amplitude = real("amplitude", amplitude, positive=True)
    f_max = 0.4 * fs if f_max is None else real("f_max", f_max, positive=True, high=0.5 * fs)
    f_min = real("f_min", f_min, positive=True)
    choice("lines", lines, ("all", "odd", "random-odd"))
    ms = multisine(f_min=f_min, f_max=f_max, rms=amplitude, period=period, phases="schroeder", lines=lines,
                   crest_iterations=20, fs=fs, seed=seed)
    n0 = int(round((ramp + settle) * fs))
    n_inj = (n_transient + n_periods) * P
    n = n0 + n_inj
    d = np.zeros(n)
    d[n0:] = np.tile(ms.period_samples(P), n_transient + n_periods)
    base = Step(final=y0, initial=0.0, rise=ramp) if ramp > 0 else None
    t = np.arange(n) / fs
    R = np.zeros((n, 3))
    if base is not None:
        R[:] = np.stack(base.evaluate(t), axis=1)
    else:
        R[:, 0] = y0
    if erase > 0:
        # hysteresis erasure: a sinusoid about y0 whose amplitude falls smoothly to zero over the
        # settling time, so that the friction state is centred on its minor loop at y0 (no drift
        # of the operating point while the injection runs)
        te = t - ramp
        on = (te >= 0) & (te < settle)
        x = np.clip(te / settle, 0.0, 1.0)
        env = erase * (1.0 - x) ** 3
        envd = -3.0 * erase * (1.0 - x) ** 2 / settle
        envdd = 6.0 * erase * (1.0 - x) / settle ** 2
        w = 2 * np.pi * erase_frequency
        sn, cs = np.sin(w * te), np.cos(w * te)
        R[:, 0] += np.where(on, env * sn, 0.0)
        R[:, 1] += np.where(on, envd * sn + env * w * cs, 0.0)
        R[:, 2] += np.where(on, envdd * sn + 2 * envd * w * cs - env * w * w * sn, 0.0)
    if injection == "reference":
        R[:, 0] += d
        R[:, 1:] = np.nan       # the controller differentiates the sampled reference
        ctrl = controller
    else:
        ctrl = InjectedController(controller, d)
    return LoopExperiment(controller=ctrl, reference=R, fs=fs, d=d, start=n0 + n_transient * P, P=P,
                          n_periods=n_periods, injection=injection, y0=y0, amplitude=amplitude, period=period,
                          min_snr=min_snr)


def loop_measurement(experiment: LoopExperiment, t, r, y, u) -> LoopMeasurement:
    """The loop estimated from the record of ``experiment`` run in a loop: ``t`` [s], ``r`` [m], ``y`` [m]
    and ``u`` [V] the recorded time, reference, measurement and written voltage of its samples (the
    injection included in ``u``)."""
    ex = experiment
    d, fs, P, n_periods, start, injection = ex.d, ex.fs, ex.P, ex.n_periods, ex.start, ex.injection
    min_snr = ex.min_snr
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    if y.shape != d.shape or u.shape != d.shape:
        raise ParameterError(f"the record of the loop experiment must hold its {d.size} samples of y and u, got "
                             f"{y.shape} and {u.shape}")

    Dp = np.fft.rfft(d[start:start + P])
    k = excited_lines(d[start:start + P])
    Dk = n_periods * Dp[k]          # the injection is exactly periodic: the sum over the periods
    # detection lines: the harmonics in the band that are not excited (nonlinear distortion only)
    det = np.setdiff1d(np.arange(max(1, int(k.min()) - 1), min(P // 2, int(k.max()) + 2)), k)
    notes = []
    if n_periods >= 3:
        def lines_spec(x, idx):
            return periodic_spectra(x[start:], n_periods, P, idx)
        notes.append("transient under each line removed (local polynomial over the non-excited bins)")
    else:  # two periods: no noise estimate
        def lines_spec(x, idx):
            return np.fft.rfft(x[start:]).reshape(-1)[n_periods * idx], np.full(idx.size, np.nan)

    def spec(x):
        """(sum over the periods at the excited lines, noise + distortion variance there)"""
        X, v = lines_spec(x, k)
        if det.size >= 4:
            Xd, vd = lines_spec(x, det)
            # local distortion power: median over the 8 nearest detection lines, noise bias removed
            pos = np.searchsorted(det, k)
            lo = np.clip(pos - 4, 0, det.size - 8) if det.size >= 8 else np.zeros_like(pos)
            w = min(8, det.size)
            win = lo[:, None] + np.arange(w)[None, :]
            dist = np.maximum(np.median(np.abs(Xd[win]) ** 2, axis=1) - np.nan_to_num(np.median(vd[win], axis=1)), 0.0)
            v = np.nan_to_num(v) + dist
        return X, v
    Yk, vy = spec(y)
    if injection == "input":
        Uk, vu = spec(u)
        Uck, vuc = spec(u - d)
        S = Uk / Dk
        T = -Uck / Dk
        L = -Uck / Uk
        rel = vuc / np.abs(Uck) ** 2 + vu / np.abs(Uk) ** 2
        notes.append("input injection: S = U/D, T = -U_c/D, L = -U_c/U per line (U_c the controller's output)")
    else:
        T = Yk / Dk
        S = 1.0 - T
        L = T / S
        rel = vy / np.abs(Yk) ** 2
        notes.append("reference injection: T = Y/D, S = 1 - T, L = T/S (the loop only for a 1-DOF controller)")
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.where(rel > 0, 1.0 / rel, np.where(np.isnan(rel), np.nan, np.inf))
    f = k * fs / P
    good = ~(snr < min_snr)            # NaN (no noise estimate with two periods) counts as good
    if good.sum() < 2:
        raise ParameterError(f"no line of the measured loop gain reaches snr >= {min_snr:g}; raise the amplitude or "
                             "the number of periods")
    margins = loop_margins(f[good], L[good])
    rec = {"t": np.asarray(t), "r": np.asarray(r), "y": y, "u": u, "d": d}
    return LoopMeasurement(f=f, L=L, S=S, T=T, snr=snr, margins=margins, injection=injection, y0=ex.y0,
                           amplitude=ex.amplitude, n_periods=n_periods, period=ex.period, fs=fs, min_snr=min_snr,
                           record=rec, notes=tuple(notes))

