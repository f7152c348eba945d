"""The paper's hysteresis-friction model (hfm), Eq. (6), identified from voltage/displacement.

What voltage and displacement identify (issue #3): b and beta2 enter only through their sum, T
and k_am only through g_u = T*k_am, the scale of z is free and one common factor on every force
coefficient leaves x(t) unchanged. The estimator therefore fits the mass-normalised invariants

    k/m [1/s^2], c/m [1/s] (c = b + beta1 sigma0 + beta2), g_u/m [N/(V kg)], psi3/m [1/(m^2 s^2)],
    beta0 sigma0/m [1/s^2], beta1 sigma0/m [1/s], sigma1 [1/m]

with sigma0 = 1, psi1 = 0, psi5 = 0, k_am = 20, beta2 = 0 and the mass m fixed at a stated value
(default 0.15 kg), and returns a :class:`~piezostage.models.StageParams`.

Quasi-static records (too slow to show the dynamics) identify only the static map
k x + psi3 x^3 + beta0 z = g_u u with z driven by the path of x: the invariants g_u/k [m/V],
psi3/k [1/m^2], beta0 sigma0/k [-] and sigma1 [1/m]. Then k/m and c/m are *stated* (not
identified) values, by default those of the nominal set (METHOD §1.5), and beta1 = 0; the model
says so, and the controller design refuses it.

Full-dynamics simulation integrates ``models._kernels.plant_rhs`` (the same function as the digital
twin) with RK4: ``substeps`` steps per sample, the input held (zero-order hold, a DAC) or
band-limited interpolated on the half-step grid. The input-output dead time of a full-dynamics
fit is continuous (fractions of a sample, see :mod:`.base`): with a zero-order hold each held
value switches ``dead_time`` after its sampling instant.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from .._validation import choice, integer, real
from ..errors import IdentificationWarning, ParameterError
from ..models._kernels import N_PLANT_P
from ..models.hysteresis._kernels import hfm_simulate
from ..models.params import IDX, PARAM_UNITS, StageParams
from ..models.twin import MAX_PLAY
from ._registry import register
from ._simulate import NOMINAL, simulate_full, simulate_qs, stage_params_from_json, stage_row
from .analysis import band_limit
from .base import Estimator
from .delay import split_delay
from .input_play import (INPUT_HYSTERESIS, MAX_WEIGHT_SUM, MERGE_TOL, PLAY_GRID_FACTOR, fit_play_grid, merge_plays,
                         play_columns, play_radii)
from .model import IdentifiedModel
from .optimise import ParamSpec, optimise
from .problem import Problem, eq_signals, path_repeat

__all__ = ["HFMEstimator", "FIXED_HFM"]

#: the values the issue fixes (identifiability), stated in every hfm model
FIXED_HFM = {"sigma0": 1.0, "psi1": 0.0, "psi5": 0.0, "k_am": 20.0, "beta2": 0.0}
#: upper bound of beta0*sigma0/k (bristle over spring stiffness; 0.36 in the nominal set): larger
#: values let the z-term replace the spring, a degenerate fit of narrow records
BETA0_K_MAX = 10.0
#: a full-dynamics fit whose residual RMS is within this factor of the estimated sensor noise is at
#: the noise floor: the global stage is skipped
FLOOR_FACTOR = 1.25

#: the fitted vector of the full model: the resonance k/m and the stiffness-normalised coefficients
#: (this decouples the well-determined static map from the dynamics); the reported invariants
#: are the mass-normalised ones of the issue
FIT_NAMES = ("k/m", "b/k", "g_u/k", "psi3/k", "beta0/k", "beta1/k", "sigma1")
FIT_UNITS = ("1/s^2", "s", "m/V", "1/m^2", "-", "s", "1/m")
QS_NAMES = ("g_u/k", "psi3/k", "beta0/k", "sigma1")
QS_UNITS = ("m/V", "1/m^2", "-", "1/m")


def _row(vals, m) -> np.ndarray:
    """packed plant row from the full-dynamics parameter vector (FIT_NAMES order:
    k/m, b/k, g_u/k, psi3/k, beta0/k, beta1/k, sigma1)"""
    km, bk, gk, p3k, b0k, b1k, s1 = vals
    k = m * km
    r = np.zeros(N_PLANT_P)
    r[IDX["m"]] = m
    r[IDX["c"]] = k * (bk + b1k)
    r[IDX["k"]] = k
    r[IDX["g_u"]] = k * gk
    r[IDX["psi3"]] = k * p3k
    r[IDX["sigma0"]] = 1.0
    r[IDX["sigma1"]] = s1
    r[IDX["beta0"]] = k * b0k
    r[IDX["beta1"]] = k * b1k
    r[IDX["u_min"]] = -1e300
    r[IDX["u_max"]] = 1e300
    return r


def _z_path(x, sigma1, periodic) -> np.ndarray:
    path, sl = path_repeat(x, periodic)
    z = np.empty_like(path)
    hfm_simulate(path, path[0], 0.0, 1.0, sigma1, z)
    return z[sl]


def _origin(prob: Problem, y: np.ndarray) -> float:
    """a guess of the output at rest (model x = 0)"""
    if not prob.periodic:
        return float(y[0])
    u = prob.u
    if u.min() >= 0 or abs(u.min()) < 0.2 * abs(u.max()):
        return float(y.min())
    return float(np.mean(y))


def _eq_inputs(prob: Problem, ds, *, zoh: bool = False):
    """the equation-error signals for the dead times ``ds``: (U (n, len(ds)), y, y', y'', periodic);
    only the input depends on the dead time, so every candidate shares one design matrix"""
    cols = []
    for d in ds:
        u, ys, yd, ydd, per = eq_signals(prob, d, zoh=zoh)
        cols.append(u)
    return np.column_stack(cols), ys, yd, ydd, per


def qs_guess(prob: Problem, ds) -> list[tuple[np.ndarray, float]]:
    """equation-error guess of (g_u/k, psi3/k, beta0/k, sigma1) and its residual RMS [V] for each
    dead time in ``ds``: least squares of u on [1, x, x^3, z(sigma1)] over a grid of sigma1 (one
    factorisation per sigma1 serves every dead time)"""
    U, ys, _, _, per = _eq_inputs(prob, ds)
    x = ys - _origin(prob, ys)
    span = float(np.ptp(x)) or 1e-9
    best: list = [None] * len(ds)
    for s1 in np.logspace(math.log10(0.2 / span), math.log10(50.0 / span), 28):
        z = _z_path(x, s1, per)
        A = np.column_stack((np.ones_like(x), x, x ** 3, z))
        C, *_ = np.linalg.lstsq(A, U, rcond=None)
        r = np.sqrt(np.mean((A @ C - U) ** 2, axis=0))
        for i in range(len(ds)):
            c = C[:, i]
            if c[1] > 0 and c[3] >= 0 and (best[i] is None or r[i] < best[i][1]):
                best[i] = (np.array([1.0 / c[1], c[2] / c[1], c[3] / c[1], s1]), float(r[i]))
    out = []
    for i in range(len(ds)):
        if best[i] is None:
            G = float(np.ptp(ys) / max(np.ptp(U[:, i]), 1e-300))
            out.append((np.array([G, 0.0, 0.1, 4.0 / span]), math.inf))
        else:
            out.append(best[i])
    return out


def _eq_play_columns(prob: Problem, d: int, radii, zoh: bool) -> np.ndarray:
    """-D_i = u - F_{r_i}[u] on the equation-error signals of dead time ``d`` (see :func:`eq_signals`)"""
    if prob.periodic:
        u = np.roll(prob.u[: prob.period], d)
        D, _ = play_columns(u, float(u[-1]), radii, periodic=True)
        if zoh:
            D = 0.5 * (D + np.roll(D, 1, axis=0))
        return -D
    D, _ = play_columns(prob.sim_input(d), prob.held_before(d), radii)
    D = D[prob.n_pre:]
    if zoh:
        D = 0.5 * (D + np.concatenate((D[:1], D[:-1])))
    return -D


def full_guess(prob: Problem, ds, m: float, zoh: bool, qs: list[np.ndarray], radii=()) -> list[tuple[float, np.ndarray]]:
    """equation-error guess of the FIT_NAMES vector for each dead time in ``ds`` (with ``qs`` its
    quasi-static guess): least squares of u on [1, x'', x', x, x^3, z, |x'| z] over a grid of sigma1
    that includes the quasi-static guesses'. Returns (residual mean square [V^2], vector) per dead
    time. With input-side play ``radii`` the columns u - F_{r_i}[u] join the regression (the input
    the dynamics see is u - sum_i w_i (u - F_i), linear in the weights w_i), and the vector is
    followed by the weights (clipped to [0, MAX_WEIGHT_SUM / n])."""
    U, ys, yd, ydd, per = _eq_inputs(prob, ds, zoh=zoh)
    n_play = len(radii)
    P = [_eq_play_columns(prob, d, radii, zoh) for d in ds] if n_play else None
    x = ys - _origin(prob, ys)
    span = float(np.ptp(x)) or 1e-9
    best: list = [None] * len(ds)
    every = list(range(len(ds)))
    # each dead time tries its own quasi-static sigma1 first, then a common grid
    own = {}
    for i, q in enumerate(qs):
        own.setdefault(float(q[3]), []).append(i)
    grid = list(own.items())
    grid += [(float(v), every) for v in np.logspace(math.log10(0.2 / span), math.log10(50.0 / span), 20)]
    for s1, cols in grid:
        z = _z_path(x, s1, per)
        A = np.column_stack((np.ones_like(x), ydd, yd, x, x ** 3, z, np.abs(yd) * z))
        if n_play:  # the play columns depend on the dead time: one regression per dead time
            sols = []
            for i in cols:
                Ai = np.column_stack((A, P[i]))
                sc = np.max(np.abs(Ai), axis=0)
                sc[sc == 0] = 1.0
                c, *_ = np.linalg.lstsq(Ai / sc, U[:, i], rcond=None)
                c = c / sc
                sols.append((c, float(np.mean((Ai @ c - U[:, i]) ** 2))))
        else:
            sc = np.max(np.abs(A), axis=0)
            sc[sc == 0] = 1.0
            C, *_ = np.linalg.lstsq(A / sc, U[:, cols], rcond=None)
            C = C / sc[:, None]
            r = np.mean((A @ C - U[:, cols]) ** 2, axis=0)
            sols = [(C[:, j], float(r[j])) for j in range(len(cols))]
        for (c, r), i in zip(sols, cols):
            if c[1] > 0 and c[3] > 0 and c[5] >= 0 and (best[i] is None or r < best[i][0]):
                best[i] = (r, c, s1)
    out = []
    for b, q in zip(best, qs):
        res, v = _full_vector(prob, None if b is None else (b[0], b[1][:7], b[2]), q)
        if n_play:
            w = np.zeros(n_play) if b is None else np.clip(b[1][7:], 0.0, MAX_WEIGHT_SUM / n_play)
            v = np.concatenate((v, w))
        out.append((res, v))
    return out


def _full_vector(prob: Problem, best, qs: np.ndarray) -> tuple[float, np.ndarray]:
    """the FIT_NAMES vector of an equation-error solution ``best`` = (residual, coefficients, sigma1)
    (None: no admissible solution; then the static part of the quasi-static guess ``qs`` and a
    stated resonance)"""
    res, coef, s1 = best if best is not None else (math.inf, np.zeros(7), qs[3])
    fs = 1.0 / prob.dt
    a_m, a_c, a_k, a_3, a_z, a_vz = coef[1:]
    if a_m > 0 and a_k > 0 and math.sqrt(a_k / a_m) / (2 * math.pi) < 0.5 * fs:
        km = a_k / a_m
        cm = max(a_c / a_m, 1e-3 * math.sqrt(km))
        b0m = max(a_z / a_m, 0.0)
        b1m = max(-a_vz / (a_m * s1), 0.0) if s1 > 0 else 0.0
        b1m = min(b1m, 0.9 * cm)
        return res, np.array([km, (cm - b1m) / km, 1.0 / a_k, a_3 / a_k, b0m / km, b1m / km, s1])
    # dynamics not resolved by equation error: static part from the quasi-static guess, a stated resonance
    fb = band_limit(prob.u, prob.dt)
    wn = 2 * math.pi * min(0.2 * fs, max(20.0 * fb, 0.02 * fs))
    km = wn * wn
    return res, np.array([km, 2 * 0.05 / wn, qs[0], qs[1], qs[2], 0.0, s1])


#: the resonance counts as determined when its signature on the record, (f_band/f1)^2 x the output's
#: spread, is at least this many times the fit's residual RMS (below, the model's structural error
#: can move it anywhere: on the unseen-PI stage of benchmarks/bench_unseen_stage.py a 70x error in k/m
#: at a ratio of 0.03; the study's twin fit on paper-multi has about 11)
RESONANCE_SIGNATURE = 3.0


def cost_of(prob: Problem, x_sim: np.ndarray) -> float:
    """mean square of the weighted residual of ``x_sim`` [m^2]"""
    r, _ = prob.residual(x_sim)
    return float(r @ r) / max(r.size, 1)


def resonance_trust(prob: Problem, p: StageParams, rms: float) -> dict:
    """whether the record determines the fitted first resonance f1: a record whose input lies below
    f_band [Hz] sees the resonance only through the quasi-static term (f_band/f1)^2 of the response
    (the mass term m x'' against k x), i.e. about (f_band/f1)^2 ptp(y); when that is not at least
    RESONANCE_SIGNATURE x the residual RMS ``rms`` [m], the fitted k/m (and with it m/g_u and c/m)
    is not identified by the record, only the static map is. ``f1_bound_hz``: the resonance whose
    signature equals the threshold, f_band sqrt(ptp(y) / (RESONANCE_SIGNATURE rms)); the record
    excludes a lower one (the bound a design assumes for a model whose resonance is not determined)"""
    f1 = math.sqrt(p.k / p.m) / (2 * math.pi)
    fb = max(band_limit(prob.u, prob.dt), 1e-12)
    spread = float(np.ptp(prob.target))
    sig = (fb / f1) ** 2 * spread
    ok = bool(sig >= RESONANCE_SIGNATURE * rms)
    # the lowest resonance the record would not show: below it the signature exceeds the threshold
    bound = fb * math.sqrt(spread / (RESONANCE_SIGNATURE * rms)) if rms > 0 else math.inf
    statement = (f"the fitted first resonance {f1:.4g} Hz is determined by the record (its signature "
                 f"{sig * 1e9:.3g} nm >= {RESONANCE_SIGNATURE:g} x the residual {rms * 1e9:.3g} nm RMS)") if ok else (
                 f"the fitted first resonance {f1:.4g} Hz is NOT determined by the record: the input lies below "
                 f"{fb:.4g} Hz, where the resonance shows only as (f_band/f1)^2 of the response ({sig * 1e9:.3g} nm), "
                 f"less than {RESONANCE_SIGNATURE:g} x the fit's residual ({rms * 1e9:.3g} nm RMS); k/m, c/m and g_u/m "
                 f"are not identified (the static map is); the record only bounds the resonance from below, "
                 f"f1 >= {bound:.4g} Hz (a lower one would show above the threshold); a design assumes it between that "
                 "bound and twice it. Identify the dynamics from a broadband record (multisine, "
                 "chirp) reaching the resonance for a better model")
    return {"f1_hz": f1, "f_band_hz": fb, "signature_m": sig, "residual_rms_m": rms, "determined": ok,
            "f1_bound_hz": bound, "statement": statement}


def search_substeps(v0, dt: float, substeps: int) -> int:
    """RK4 steps per sample for the search from the guess ``v0`` (FIT_NAMES order): the fewest that
    keep w h <= 0.1 at the guessed resonance w = sqrt(k/m (1 + 2 beta0/k)) (RK4's relative error
    ~(w h)^4 / 120 < 1e-6), never more than the model's ``substeps``"""
    w = math.sqrt(max(v0[0] * (1.0 + 2.0 * max(v0[4], 0.0)), 0.0))
    return int(min(substeps, max(2, math.ceil(w * dt / 0.1))))


@register
class HFMEstimator(Estimator):
    """Identify the paper's hysteresis-friction stage model (Eq. (6)); returns StageParams.

    Options beyond :class:`~piezostage.identification.base.Estimator`'s: ``m`` the stated moving
    mass [kg] (default 0.15 kg; the data identify only mass-normalised values), ``substeps`` RK4
    steps per sample (full dynamics; raised automatically when the fitted resonance needs it),
    ``hold`` "zoh" (DAC, default for voltage inputs) or "smooth" (band-limited interpolation),
    ``input_hysteresis`` None (Eq. (6) alone, the paper's structure) or "play": at most ``n_play`` play
    operators on the input before the dynamics (radii selected on a fine grid over the input range, then
    radii and weights fitted with the dynamics; full dynamics only), see :mod:`.input_play`. Eq. (6)'s own
    hysteresis-friction stays in the model (beta0 may fit to ~0).

    >>> est = HFMEstimator(m=0.15, dynamics="full")
    >>> est.m
    0.15
    """

    family = "hfm"

    def __init__(self, *, m: float = 0.15, substeps: int = 10, hold: str | None = None, dynamics: str = "auto",
                 input_unit: str = "V", output_unit: str = "m", max_dead_time: float | None = None,
                 u_limits=None, seed: int = 0, n_global: int = 24, n_starts: int = 3, max_nfev: int = 200,
                 max_samples: int = 100_000, creep: int = 0, creep_drive: str = "displacement",
                 input_hysteresis: str | None = None, n_play: int = 6, progress=None):
        super().__init__(dynamics=dynamics, input_unit=input_unit, output_unit=output_unit,
                         max_dead_time=max_dead_time, u_limits=u_limits, seed=seed, n_global=n_global,
                         n_starts=n_starts, max_nfev=max_nfev, max_samples=max_samples, creep=creep,
                         creep_drive=creep_drive, progress=progress)
        self.m = m
        self.substeps = substeps
        self.hold = hold
        self.input_hysteresis = input_hysteresis
        self.n_play = n_play

    # -- fitting ---------------------------------------------------------------------------------
    def _check_options(self):
        super()._check_options()
        choice("input_hysteresis", self.input_hysteresis, INPUT_HYSTERESIS)
        integer("n_play", self.n_play, low=1, high=MAX_PLAY)

    def _hold(self) -> str:
        h = self.hold_default[self.input_unit] if self.hold is None else self.hold
        if h not in ("zoh", "smooth"):
            raise ParameterError(f"hold must be 'zoh' or 'smooth', got {h!r}")
        return h

    def _fit(self, prob: Problem, dyn: str, max_d: int):
        m = real("m", self.m, positive=True)
        substeps = integer("substeps", self.substeps, low=1, high=1000)
        hold = self._hold()
        plays = choice("input_hysteresis", self.input_hysteresis, INPUT_HYSTERESIS)
        radii: tuple = ()
        if plays == "play":
            n_play = integer("n_play", self.n_play, low=1, high=MAX_PLAY)
            if dyn != "full":
                raise ParameterError("input_hysteresis='play' needs full dynamics (dynamics='full'); the record was "
                                     "classified quasi-static")
            radii = play_radii(prob.u, n_play)
        self._play_specs = None
        # dead time and the static part by equation error
        self._report(0.02, "initial guess (equation error)")
        ds = list(range(0, max_d + 1))
        guesses = [(g, d) for g, d in zip(qs_guess(prob, ds), ds)]
        (qs0, _), d0 = min(guesses, key=lambda g: g[0][1])
        span = float(np.ptp(prob.target)) or 1e-9
        if dyn == "quasi-static":
            specs = [ParamSpec("g_u/k", "m/V", qs0[0], qs0[0] / 1e3, qs0[0] * 1e3, log=True),
                     ParamSpec("psi3/k", "1/m^2", qs0[1], -0.1 / span ** 2, 10.0 / span ** 2, scale=1.0 / span ** 2),
                     ParamSpec("beta0/k", "-", min(max(qs0[2], 1e-3), 9.0), 0.0, BETA0_K_MAX, scale=max(qs0[2], 0.05)),
                     ParamSpec("sigma1", "1/m", qs0[3], 1e-3 / span, 1e4 / span, log=True)]

            def run(vals, d):
                return simulate_qs(np.array(vals), prob.sim_input(d))
        else:
            # dead time by the equation-error residual of the full model
            fg = full_guess(prob, ds, m, hold == "zoh", [g[0] for g, _ in guesses], radii)
            _, d0, v0 = min(((r, d, v) for (r, v), d in zip(fg, ds)), key=lambda c: c[0])
            self._play_d0 = d0
            h = prob.dt / substeps
            wmax2 = (2.0 / h) ** 2
            km0 = v0[0]
            tau = 1.0 / math.sqrt(km0)
            specs = [ParamSpec("k/m", "1/s^2", km0, km0 / 1e4, 0.5 * wmax2, log=True),
                     ParamSpec("b/k", "s", v0[1], 0.0, 100.0 * tau, scale=max(v0[1], 1e-2 * tau)),
                     ParamSpec("g_u/k", "m/V", v0[2], v0[2] / 1e3, v0[2] * 1e3, log=True),
                     ParamSpec("psi3/k", "1/m^2", v0[3], -0.1 / span ** 2, 10.0 / span ** 2,
                               scale=max(abs(v0[3]), 0.01 / span ** 2)),
                     ParamSpec("beta0/k", "-", min(v0[4], 9.0), 0.0, BETA0_K_MAX, scale=max(v0[4], 0.01)),
                     ParamSpec("beta1/k", "s", v0[5], 0.0, 100.0 * tau, scale=max(v0[5], 0.05 * v0[1] + 1e-3 * tau)),
                     ParamSpec("sigma1", "1/m", v0[6], 1e-3 / span, 1e4 / span, log=True)]
            # the play weights: held at their equation-error guess while the dynamics are searched
            # (the usual hfm fit on the input after the plays), then polished jointly (_finish)
            w_hi = MAX_WEIGHT_SUM / max(len(radii), 1)
            play_specs = [ParamSpec(f"play_w{i}", "-", float(v0[7 + i]), 0.0, w_hi, scale=0.05)
                          for i in range(len(radii))]
            w_fixed = np.array([sp.value for sp in play_specs])
            self._play_specs = play_specs or None
            self._play_guess = [sp.value for sp in specs] + [sp.value for sp in play_specs]
            # the radii the simulator uses: the coarse grid during the search, then those selected (_finish)
            self._play_radii = tuple(radii)
            play_cache: dict = {}

            def sim_input(vals, dd, rr=None):
                """the input the dynamics see (after the input-side plays of radii ``rr``, default the
                current ones, weights vals[7:]) and the value before it"""
                ui, ub = prob.sim_input(dd), prob.held_before(dd)
                rr = self._play_radii if rr is None else tuple(rr)
                if not rr:
                    return ui, ub
                if (dd, rr) not in play_cache:
                    if len(play_cache) > 16:  # radii being fitted: the columns change with every evaluation
                        play_cache.clear()
                    play_cache[(dd, rr)] = play_columns(ui, ub, rr)
                D, Db = play_cache[(dd, rr)]
                w = np.asarray(vals[7:7 + len(rr)], dtype=float) if len(vals) > 7 else w_fixed
                return ui + D @ w, float(ub + Db @ w)

            def run(vals, delay, ns=substeps, rr=None):
                # ``delay`` in samples, fractions allowed: the ZOH switching instant is integrated
                # exactly (the RK4 step it falls in is split), so the output is smooth in it
                dd, f = split_delay(delay)
                row = _row(vals[:7], m)
                ui, ub = sim_input(vals, dd, rr)
                if hold == "zoh":
                    return simulate_full(row, ui, prob.dt, ns, hold="zoh", frac=f, u_before=ub)
                if radii:
                    raise ParameterError("input_hysteresis='play' needs hold='zoh' (the plays act on the held input)")
                uh = prob.upsampled(delay, 2 * ns, "fft" if prob.periodic else "sinc")
                return simulate_full(row, ui, prob.dt, ns, hold="smooth", uh=uh)

        profile = None
        if dyn == "full":
            # global stage: profile over the resonance (the least determined direction for slow inputs)
            fs = 1.0 / prob.dt
            f_lo = 1e-3 * fs
            f_hi = min(0.3 * fs, math.sqrt(0.5 * wmax2) / (2 * math.pi))
            n_grid = max(3, int(math.ceil(2 * math.log2(f_hi / f_lo))) + 1) if f_hi > f_lo else 3
            n_grid = min(n_grid, max(3, self.n_global))
            grid = (2 * math.pi * np.geomspace(f_lo, f_hi, n_grid)) ** 2
            profile = (0, grid)
        fast = None
        if dyn == "full":
            # a local fit from the equation-error guess, the dead time free within one sample of its
            # guess; at the noise floor no global search can do meaningfully better, so it is skipped
            # The search integrates with fewer RK4 steps where the guessed resonance allows (w h <= 0.1:
            # a relative error of ~1e-6 of the response), then a short polish with the model's own steps.
            guess = [sp.value for sp in specs]
            ns_fast = search_substeps(v0, prob.dt, substeps)
            fast = self._local_fit_with_delay(specs, lambda v, dl: prob.residual(run(v, dl, ns_fast))[0], prob, d0,
                                              max_d)
            n_fast = fast[3]["n_evaluations"]
            if ns_fast < substeps:
                for sp, v in zip(specs, fast[0]):
                    sp.value = float(v)
                fast = self._local_fit_with_delay(specs, lambda v, dl: prob.residual(run(v, dl))[0], prob, d0, max_d,
                                                  start=fast[1], max_nfev=max(10, self.max_nfev // 10))
                n_fast += fast[3]["n_evaluations"]
            for sp, v in zip(specs, guess):  # the global stage below starts from the guess again
                sp.value = v
            fast[3]["n_evaluations"] = n_fast
            fast[3]["search_substeps"] = ns_fast
            if fast[2] <= self._floor_cost(prob):
                vals, delay_best, cost, info = fast
                info["global_stage"] = ("skipped: the local fit from the equation-error guess reaches the noise floor "
                                        f"(residual RMS <= {FLOOR_FACTOR:g} x the estimated sensor noise)")
                return self._finish(prob, dyn, m, hold, substeps, specs, vals, delay_best, run, max_d,
                                    {**info, "dead_time_fit": "continuous (fractions of a sample): polished jointly "
                                     f"within one sample of the equation-error guess ({d0} samples)"})
        vals, cost, info = self._run_optimiser(specs, lambda v: prob.residual(run(v, d0))[0], label="",
                                               profile=profile)
        if fast is not None:
            info["n_evaluations"] = info.get("n_evaluations", 0) + fast[3]["n_evaluations"]
        # whole-sample dead time re-checked one sample either side
        d_best, best = d0, (vals, cost)
        for dn in (d0 - 1, d0 + 1):
            if 0 <= dn <= max_d:
                for s, v in zip(specs, vals):
                    s.value = float(v)
                v2, c2, _ = optimise(specs, lambda v: prob.residual(run(v, dn))[0], seed=self.seed, n_global=0,
                                      n_starts=1, spread=3.0, max_nfev=max(20, self.max_nfev // 4))
                if c2 < best[1] * (1 - 1e-9):
                    d_best, best = dn, (v2, c2)
        vals, cost = best
        if dyn == "full" and max_d > 0:
            # full dynamics: the dead time is continuous, polished with the other parameters from the
            # whole-sample optimum (the search over whole samples above keeps it robust)
            vals, delay_best, cost, n_ref = self._refine_dead_time(
                specs, vals, cost, lambda v: prob.residual(run(v[:-1], v[-1]))[0], d_best, max_d)
            info["dead_time_refine_evaluations"] = n_ref
            info["dead_time_fit"] = (f"continuous (fractions of a sample): whole samples 0 to {max_d} searched, "
                                     f"then polished jointly from {d_best} samples")
            if fast is not None and fast[2] < cost:  # the local fit from the guess was better after all
                vals, delay_best, cost = fast[0], fast[1], fast[2]
        else:
            if d_best != d0:
                for s, v in zip(specs, vals):
                    s.value = float(v)
                vals, _, _ = optimise(specs, lambda v: prob.residual(run(v, d_best))[0], seed=self.seed, n_global=0,
                                       n_starts=1, spread=3.0, max_nfev=self.max_nfev)
            delay_best = float(d_best)
            info["dead_time_fit"] = "whole samples" if dyn == "quasi-static" else "fixed at 0"
        return self._finish(prob, dyn, m, hold, substeps, specs, vals, delay_best if dyn == "full" else d_best, run,
                            max_d, info)

    def _finish(self, prob, dyn, m, hold, substeps, specs, vals, delay_best, run, max_d, info):
        """the model of the fitted vector ``vals`` and dead time ``delay_best`` [samples]; with
        input-side plays (``self._play_specs``) the plays are first selected and polished with the
        dynamics and the dead time (:meth:`_select_plays`)"""
        play_specs = getattr(self, "_play_specs", None)
        if dyn == "full" and play_specs:
            vals, delay_best, info = self._select_plays(prob, specs, vals, delay_best, run, max_d, info)
            specs = list(specs) + self._play_specs
            self._play_specs = None
        x_fit = run(vals, delay_best)
        _, offset = prob.residual(x_fit)
        params, fixed_note = self._stage_params(vals[:len(FIT_NAMES)] if dyn == "full" else vals, dyn, m, prob)
        model = self._base_model(prob, dyn, hold=hold, substeps=substeps)
        radii = self._play_radii if dyn == "full" and len(vals) > len(FIT_NAMES) else ()
        plays = tuple((r, float(w)) for r, w in zip(radii, vals[len(FIT_NAMES):]))
        model = dataclasses.replace(model, params=params.replace(u_min=model.u_min if model.u_min is not None else -1e9,
                                                                 u_max=model.u_max if model.u_max is not None else 1e9),
                                    dead_time=delay_best * prob.dt, offset=offset, input_play=plays)
        if plays:
            fixed_note = {**fixed_note, "input_play": f"{len(plays)} play operators on the input before the dynamics, "
                          f"radii selected on a grid of {PLAY_GRID_FACTOR} x {self.n_play} over the input range "
                          f"[{self.input_unit}] (weights >= 0 fitted there, contiguous runs merged), then radii and "
                          "weights fitted with the dynamics"}
        if dyn == "full":
            info = {**info, "resonance": resonance_trust(prob, params, float(np.sqrt(cost_of(prob, x_fit))))}
            if not info["resonance"]["determined"]:
                warnings.warn(f"hfm: {info['resonance']['statement']}", IdentificationWarning, stacklevel=4)
        info = {**info, "fixed": fixed_note,
                "fitted_parameters": {**dict(zip([s.name for s in specs], map(float, vals))),
                                      "dead_time [samples]": delay_best},
                "dead_time_search_samples": [0, max_d]}
        return model, info

    def _select_plays(self, prob, specs, vals, delay_best, run, max_d, info):
        """the input plays of a full-dynamics fit whose dynamics ``vals`` [:7] were searched with the weights
        held on the coarse grid: from each of two starts (the search's optimum and the equation-error
        guess, since the search can slide along a weakly determined resonance), the weights on a grid
        PLAY_GRID_FACTOR x as fine (:func:`fit_play_grid`, the dynamics held), merged to at most ``n_play``
        plays (:func:`merge_plays`), then the dynamics, the merged weights and radii and the dead time polished
        together; the better start is kept and plays of (nearly) zero weight dropped. Sets ``self._play_radii`` /
        ``self._play_specs`` and returns (vals, delay, info)."""
        n_play = len(self._play_radii)
        fine = play_radii(prob.u, PLAY_GRID_FACTOR * n_play)
        step = fine[1] - fine[0] if len(fine) > 1 else fine[0]
        coarse = np.asarray(self._play_radii)
        polished, n_ev = [], 0
        for start_vals, start_d in ((list(vals), delay_best), (list(self._play_guess), float(self._play_d0))):
            dyn7 = list(start_vals[:len(FIT_NAMES)])
            w0 = np.zeros(len(fine))  # the coarse weights at their place in the fine grid
            for r, w in zip(coarse, start_vals[len(FIT_NAMES):]):
                w0[int(np.argmin(np.abs(np.asarray(fine) - r)))] += w
            wf, _, nev = fit_play_grid(lambda w: prob.residual(run(dyn7 + list(w), start_d, rr=fine))[0], len(fine),
                                       w0)
            plays = merge_plays(fine, wf, n_play) or tuple(zip(coarse, start_vals[len(FIT_NAMES):]))
            k = len(plays)
            # each weight may grow by an equal share of what the sum bound leaves (the sum stays <= MAX_WEIGHT_SUM);
            # each radius moves within two fine-grid steps of where the merge put it
            slack = max(MAX_WEIGHT_SUM - sum(w for _, w in plays), 0.0) / k
            p_specs = [ParamSpec(f"play_w{i}", "-", float(w), 0.0, float(w) + slack, scale=0.05)
                       for i, (_, w) in enumerate(plays)]
            r_specs = [ParamSpec(f"play_r{i}", self.input_unit, float(r), max(r - 2 * step, 0.25 * step), r + 2 * step,
                                 scale=step) for i, (r, _) in enumerate(plays)]
            all_specs = list(specs) + p_specs + r_specs
            for sp, v in zip(all_specs, dyn7 + [w for _, w in plays] + [r for r, _ in plays]):
                sp.value = float(v)
            n7 = len(FIT_NAMES) + k
            fit = self._local_fit_with_delay(
                all_specs, lambda v, dl: prob.residual(run(v[:n7], dl, rr=v[n7:]))[0], prob, int(round(start_d)),
                max_d, start=start_d)
            n_ev += nev + fit[3]["n_evaluations"]
            polished.append((fit, k))
        (v, delay, _, _), k = min(polished, key=lambda c: c[0][2])
        n7 = len(FIT_NAMES) + k
        # plays whose weight the polish took to (nearly) zero are dropped (below MERGE_TOL x the sum: they change
        # nothing measurable), the rest sorted by radius
        w, r = np.asarray(v[len(FIT_NAMES):n7]), np.asarray(v[n7:])
        keep = [i for i in np.argsort(r) if w[i] > MERGE_TOL * max(w.sum(), 1e-300)]
        self._play_radii = tuple(float(r[i]) for i in keep)
        self._play_specs = [ParamSpec(f"play_w{j}", "-", float(w[i]), 0.0, 1.0) for j, i in enumerate(keep)]
        info = {**info, "n_evaluations": info.get("n_evaluations", 0) + n_ev,
                "input_play_fit": f"weights held on a grid of {n_play} radii during the search; then, from the "
                                  f"search's optimum and from the equation-error guess, the weights fitted on a grid of "
                                  f"{len(fine)} radii with the dynamics held, contiguous runs merged into at most "
                                  f"{n_play} plays, and their radii and weights polished jointly with the dynamics and "
                                  f"the dead time; the better start kept, plays below {MERGE_TOL:g} x the summed weight dropped",
                "input_play_radii": list(self._play_radii)}
        return [*v[:len(FIT_NAMES)], *(w[i] for i in keep)], delay, info

    def _stage_params(self, vals, dyn, m, prob):
        if dyn == "quasi-static":
            G, p3, b0, s1 = vals
            km = NOMINAL.k / NOMINAL.m
            k = m * km
            c = NOMINAL.c / NOMINAL.m * m
            note = {**FIXED_HFM, "m_kg": m, "beta1": 0.0,
                    "statement": (f"sigma0 = 1, psi1 = psi5 = 0, k_am = 20, beta2 = 0 and m = {m:g} kg fixed (issue #3); "
                                  f"quasi-static record: k/m = {km:.6g} 1/s^2 and c/m = {c / m:.6g} 1/s are STATED "
                                  "(nominal set), not identified, and beta1 = 0")}
            p = StageParams(m=m, k=k, b=c, T=G * k / 20.0, k_am=20.0, psi=(0.0, p3 * k, 0.0), sigma0=1.0, sigma1=s1,
                            beta0=b0 * k, beta1=0.0, beta2=0.0)
            return p, note
        km, bk, gk, p3k, b0k, b1k, s1 = vals
        k = km * m
        note = {**FIXED_HFM, "m_kg": m,
                "statement": f"sigma0 = 1, psi1 = psi5 = 0, k_am = 20, beta2 = 0 and m = {m:g} kg fixed (issue #3); "
                             "the data identify the mass-normalised invariants"}
        p = StageParams(m=m, k=k, b=bk * k, T=gk * k / 20.0, k_am=20.0, psi=(0.0, p3k * k, 0.0), sigma0=1.0,
                        sigma1=s1, beta0=b0k * k, beta1=b1k * k, beta2=0.0)
        return p, note

    # -- family interface --------------------------------------------------------------------------
    @classmethod
    def simulate_params(cls, model: IdentifiedModel, u, dt, *, x0=None, periodic=False, prob=None, d=0, frac=0.0,
                        u_before=None):
        p: StageParams = model.params
        if model.dynamics == "quasi-static":
            if p.psi[2] != 0.0:
                raise ParameterError("the quasi-static hfm simulator supports psi5 = 0 only")
            ke = p.k + p.psi[0]
            q = np.array([p.g_u / ke, p.psi[1] / ke, p.beta0 * p.sigma0 / ke, p.sigma1])
            xs = None if x0 is None else (x0[0], x0[1] / p.sigma0)
            return simulate_qs(q, np.ascontiguousarray(u, dtype=float), x0=xs)
        substeps = model.substeps
        w = math.sqrt((p.k + 2 * p.beta0 * p.sigma0) / p.m)
        substeps = max(substeps, int(math.ceil(w * dt / 1.5)))
        uh = None
        if model.hold != "zoh" and prob is not None:
            uh = prob.upsampled(d + frac, 2 * substeps, "fft" if prob.periodic else "sinc")
        return simulate_full(stage_row(p), np.ascontiguousarray(u, dtype=float), dt, substeps, hold=model.hold,
                             periodic=periodic, uh=uh, x0=x0, frac=frac, u_before=u_before)

    @classmethod
    def state_names(cls, model):
        if model.dynamics == "quasi-static":
            return ("x_m", "z_m")
        return ("x_m", "v_m_per_s", "z_m")

    @classmethod
    def params_to_json(cls, model):
        d = {k: {"value": float(v), "unit": PARAM_UNITS[k]} for k, v in model.params.to_dict().items()}
        d["g_u"] = {"value": float(model.params.g_u), "unit": "N/V", "note": "T*k_am"}
        d["c"] = {"value": float(model.params.c), "unit": "N*s/m", "note": "b + beta1*sigma0 + beta2"}
        return d

    @classmethod
    def params_from_json(cls, d, proto):
        return stage_params_from_json(d)

    @classmethod
    def invariants(cls, model):
        p = model.params
        if model.dynamics == "quasi-static":
            return {"g_u/k": p.g_u / p.k, "psi3/k": p.psi[1] / p.k, "beta0*sigma0/k": p.beta0 * p.sigma0 / p.k,
                    "sigma1": p.sigma1}
        return p.invariants()
