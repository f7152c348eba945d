"""The AISMC designed by simulation (``ps.design_aismc``), above the simulator: the §3.8 rule design of
:func:`piezostage.controllers.design.aismc_rules`, its bandwidth chosen on the design stage, and, with
``uncertainty=``, the scenario-based choice of its stiffness-estimate settings (issue 10).

The bandwidth search. With ``auto=True`` (default) and no forced ``bandwidth``, the design is chosen by simulating
the sampled loop with the compiled simulator on a *design stage*: the nominal model with the
model's loop lag, sensor noise, quantisation and input saturation, tracking a 0.25 s
multi-frequency reference. For each boundary-layer gain a in {1, 0.75, 0.55} x the rule and each
rho_l in {0.5, 0.75, 1} (unless forced), a grid and a bisection find the largest bandwidth f_crit
whose loop is stable (no divergence, no saturation, K_hat below K_max, no jump of the error); the
candidate is f_n = f_crit / 1.3, i.e. the loop stays stable at 1.3 x its bandwidth (1.65 in the robust
variant); for an identified model, at most 0.5 f_1 (``F1_FRACTION``, f_1 the model's first resonance: the
rules' resonance bound). The search may go past the rules' lag bound, since the design stage simulates the
lag, but an identified model's design not past the resonance bound: the design stage simulates the
model's own resonance, so it cannot show what an error in it does, and a record far below the resonance
pins down its damping and the dead time poorly (``benchmarks/bench_unseen_stage.py``: a model identified
with 5x the stage's modal damping and a seventh of its dead time passed the design stage up to 455 Hz;
designed at 276 Hz = 0.57 f_1 it went unstable on the stage; at the bound, 243 Hz, it tracks at 0.81 per
mille). A Stage or StageParams is taken as the truth the user states and is not capped (the ideal twin's
fixed-time design needs its bandwidth for the finite-time transient). Among the
candidates the one with the best rejection of a matched disturbance at 20 Hz by the analytic
estimate (E1)/(E2) of METHOD §3.7 (|e1/Delta| ~ w^2 / (c_z k1)) is kept. The observer pole follows
p_o >= 4 w_n; the as-written variant does not push it higher, because the lightly damped modes above
the first resonance that limit it are not in the model. The robust variant does (ROBUST_PO_FACTOR):
measured on the twin with its second mode, the faster velocity estimate lowers the worst draw of the
default uncertainty set (benchmarks/RESULTS.md); on a stage with strong unmodelled modes near 3 kHz
the as-written pole is the safer choice. If no candidate passes, the rules fall back to a smaller a, a
softer observer correction and lower bandwidths. :class:`~piezostage.errors.DesignError` is raised,
naming the rule and by how much, when forced options break p_o T_s <= 1 or a T_s <= 0.3 or give an
unstable sampled loop, and when no bandwidth at all gives a stable loop on the design model (the
sampling rate too low for the model's resonance: on the twin below 6 kHz). Between 6 and 8 kHz a
design can pass the design model and still fail on the full twin (the unmodelled 4.2 kHz mode
aliases, the true plant differs): measured on the twin's multi-frequency reference, 1259 / 117 /
3.7 / 2.7 / 1.4 per mille at 6 / 7 / 7.5 / 8 / 10 kHz. Check a low-rate design with
:func:`~piezostage.simulation.simulate` or :func:`~piezostage.scale.monte_carlo` first.

Why ``purpose="learning"``. With a learned feedforward (:mod:`piezostage.learning`) doing the
tracking, what is left on the true displacement is the sensor noise n the feedback feeds back,
x = -T(z) n (T the complementary sensitivity): the feedback should pass little noise, not track
tightly, and the learning removes the repeated error a softer loop leaves. The tracking design's
linearised T peaks at about 2.6 near 300-400 Hz on the twin (the LQR pair at zeta = 1/sqrt(2) inside
the s-loop of gain a, with the dual observer's correction and the lag prediction); the learning
design keeps the tracking design's bandwidth f_n, boundary-layer gain a and HGO pole and damps that
peak: zeta = 0.85 (k2 = 1.7 w_n), rho_l = 0.35 (a softer dual-observer correction: the search picks
the largest rho_l, 1, for the 20 Hz disturbance rejection) and the lag prediction tau_p = 0.85 tau_loop
(the upper end of the best-decay range above); it is then checked on the design stage as a forced
design. Measured on the full twin at 20 kHz, multi (benchmarks/RESULTS.md, "Learning feedforward"):
the part of the true error that changes with the noise draw falls from 0.038 to 0.031 per mille,
and with learning the error after 10 trials from 0.039 to 0.032. Without learning the loop tracks a
little less tightly and is still robust (bench_robustness: stiffness x0.7 / x1.3 1.4 / 1.5 against
0.77 / 1.04 per mille, no trip; the default set's 256 draws: worst 1.98 against 1.63, median 0.98
against 0.65, no trip). Chosen on those measurements: zeta = 1 passes less noise still (0.029) but trips on plants whose mass and stiffness
are both low (m x0.72, k x0.77: the stiffness over-cancellation and the larger k2 together); a
lower bandwidth passes *more* noise on this loop (zeta = 1, rho_l = 1: f_n = 200 / 276 / 350 /
425 Hz gave 0.045 / 0.037 / 0.033 / 0.034), and an HGO pole of 2-2.4 kHz instead of 2.9 lost the
stiffness x0.7 case (2.8-5.3 per mille or a trip): the peak, not the bandwidth, carries the noise.

The scenario search (:func:`robust_aismc`): the design above, then its stiffness-estimate settings (and
bandwidth) chosen by simulating candidates on a batch of perturbed plants and taking the best
worst case. Scenarios: ``draws`` plants of the uncertainty set (default :data:`~.robustness.DEFAULT_UNCERTAINTY`,
seed ``scenario_seed``) around the design model, simulated on the *design stage* (the realism the
design knows: delay, lags, noise, quantisation; not the twin's unmodelled second mode or creep),
multi-frequency reference, 0.4 s, RMS error over the last half. Candidates: the running-mean
window ``k_window`` of the stiffness estimate in :data:`K_WINDOWS_HZ`, its rate ``k_adapt`` in
:data:`K_ADAPTS` and the bandwidth at :data:`F_FACTORS` of the simulation design's. The chosen
candidate has the smallest worst case (then median) among those whose nominal error is at most
:data:`NOMINAL_SLACK` x the base design's. The report then measures it over the set and finds
the largest single stiffness and mass deviations it survives (RMS <= :data:`SURVIVE_PERMILLE`
per mille, no supervisor trip, on a grid of factors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import inspect

from .._validation import choice, integer, real
from ..controllers.aismc import AISMC, AISMCGains
from ..controllers.design import (
    FS_DESIGN_RANGE,
    LEARNING_LAG_FRACTION,
    LEARNING_RHO_L,
    LEARNING_ZETA,
    PURPOSES,
    aismc_rules,
    design_model,
    rejection_objective,
)
from ..errors import DesignError, ParameterError, SimulationError
from ..models.twin import Stage
from ..signals.library import multi_reference
from ..simulation.engine import simulate, simulate_batch
from .designs import provide
from .robustness import DEFAULT_UNCERTAINTY, _scaled, as_uncertainty

__all__ = ["design_aismc", "robust_aismc", "robustness_report", "RobustDesignReport", "loop_check", "K_WINDOWS_HZ",
           "K_ADAPTS", "F_FACTORS", "SURVIVE_PERMILLE", "NOMINAL_SLACK"]

# ---- the bandwidth search
_AUTO_FACTORS = (0.5, 0.7, 1.0, 1.3, 1.7, 2.2)
_BISECT = 3
_JUMP = 2.0
#: boundary-layer gains tried, relative to the rule
_A_FACTORS = (1.0, 0.75, 0.55)
#: dual-observer damping parameters rho_l tried (rule 1, rho_l in (0, 1])
_RHO_L = (0.5, 0.75, 1.0)
_DESIGN_DURATION = 0.25
_WINDOW_START = 0.1

# ---- the scenario search

K_WINDOWS_HZ = (0.05, 0.1, 0.15)
K_ADAPTS = (3.0, 5.0, 10.0)
#: bandwidth candidates, relative to the simulation design's f_n (which is f_crit / ROBUST_MARGIN): a lower
#: f_n trades tracking for a margin against plants with a higher loop gain (low mass, high T, low k)
F_FACTORS = (0.9, 1.0, 1.1)
NOMINAL_SLACK = 1.1
SURVIVE_PERMILLE = 2.5
_DURATION = 0.4
_STIFF = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4)
_STIFF_UP = (1.1, 1.2, 1.3, 1.4, 1.5, 1.7, 2.0)
_MASS = (1.25, 1.5, 2.0, 2.5, 3.0, 4.0)


def loop_check(gains: AISMCGains, stage: Stage, *, seed: int = 0, duration: float = _DESIGN_DURATION) -> dict:
    """simulate ``gains`` on ``stage`` tracking the multi-frequency reference for ``duration`` [s] (sensor
    noise of ``seed``); returns {"ok", "e_rms" [per mille], "growth", "saturated", "reason"} over the window
    after 0.1 s"""
    try:
        res = simulate(stage, controller=AISMC(gains), reference=multi_reference(), duration=duration, fs=gains.fs,
                       seed=seed)
    except SimulationError as exc:
        return {"ok": False, "e_rms": math.inf, "growth": math.inf, "saturated": 1.0, "reason": str(exc)}
    n0 = int(round(_WINDOW_START * gains.fs))
    e = res.x[n0:, 0] - res.r[n0:, 0]
    rng = float(np.ptp(res.r[n0:, 0]))
    h = e.size // 2
    e_rms = 1000 * float(np.sqrt(np.mean(e**2))) / rng
    first = float(np.sqrt(np.mean(e[:h] ** 2)))
    last = float(np.sqrt(np.mean(e[h:] ** 2)))
    growth = last / max(first, 1e-12)
    sat = float(np.mean(res.monitors["saturated"][n0:, 0] != 0))
    kmax_hit = float(np.max(res.monitors["K_hat"][n0:, 0])) >= 0.999 * gains.K_max
    reason = ""
    if not np.isfinite(e_rms):
        reason = "non-finite error"
    elif sat > 0.002:
        reason = f"the output saturated on {100 * sat:.2g} % of the samples"
    elif kmax_hit:
        reason = "the adaptive gain reached K_max"
    elif e_rms > 50.0:
        reason = f"the tracking error is {e_rms:.3g} per mille of range (limit cycle or instability)"
    return {"ok": not reason, "e_rms": e_rms, "growth": growth, "saturated": sat, "reason": reason}


def _search_design(model, *, auto: bool = True, seed: int = 0, purpose: str = "tracking", **options) -> AISMCGains:
    """the rule design of ``options`` (:func:`~piezostage.controllers.design.aismc_rules`), its bandwidth,
    boundary-layer gain and rho_l chosen on the design stage (module docstring) unless ``auto=False``, the
    "as-written" variant or a forced ``bandwidth`` (then only checked); ``purpose="learning"``: the
    learning design of the module docstring"""
    purpose = choice("purpose", purpose, PURPOSES)
    if purpose == "learning":
        return _learning_design(model, dict(_RULE_DEFAULTS, **options, auto=auto, seed=seed))
    seed = integer("seed", seed, low=0)
    if not isinstance(auto, bool):
        raise ParameterError(f"auto must be True or False, got {auto!r}")
    r = aismc_rules(model, **options)
    if not auto or not r.robust:
        return r.design
    dm = r.model
    stage, fs, rule_design, forced = dm.stage, r.design.fs, r.design, r.forced

    def check(g):
        # the auto-design and the stability checks run the fixed-time mode's steady law (LQR):
        # the gain table only shapes the first T_f and is checked separately below
        worst = None
        for st in dm.check_stages or (stage,):  # an undetermined resonance: both ends of its assumed range
            c = loop_check(g.replace(mode="lqr"), st, seed=seed)
            if not c["ok"]:
                return c if st is stage else dict(c, reason=f"on {st.name}: {c['reason']}")
            worst = c if worst is None or c["e_rms"] > worst["e_rms"] else worst
        return worst

    if r.bandwidth_forced:
        res = check(rule_design)
        if not res["ok"]:
            raise DesignError(f"the forced design (f_n = {rule_design.f_n:g} Hz{_describe_forced(forced)}) gives an unstable "
                              f"sampled loop on the design model at fs = {fs:g} Hz: {res['reason']}")
        _check_fixed_time(rule_design, stage, seed, forced)
        return rule_design

    def search(a_here, rho_l_here, factors):
        """largest stable bandwidth f_crit on the design stage (grid, then bisection); the design is
        f_crit / r.margin. Returns (objective, f_n, gains) or None if the lowest factor is unstable."""
        make = lambda f_n: r.make(f_n, a_here, rho_l_here)  # noqa: E731
        results = {}
        ref = [math.inf]

        def run(f_n):
            if f_n not in results:
                c = check(make(f_n))
                # a jump of the error above twice the best seen marks the onset of a limit cycle
                if c["ok"] and c["e_rms"] > _JUMP * ref[0]:
                    c = dict(c, ok=False, reason=f"the error jumped to {c['e_rms']:.3g} per mille (from {ref[0]:.3g})")
                if c["ok"]:
                    ref[0] = min(ref[0], c["e_rms"])
                results[f_n] = c
            return results[f_n]

        lo = hi = None
        for fac in factors:
            if run(r.f_rule * fac)["ok"]:
                lo = r.f_rule * fac
            else:
                hi = r.f_rule * fac
                break
        if lo is None:
            return None
        if hi is not None:
            for _ in range(_BISECT):
                mid = math.sqrt(lo * hi)
                if run(mid)["ok"]:
                    lo = mid
                else:
                    hi = mid
        f_n = min(lo / r.margin, f_cap)
        # the design point itself: stable (the jump rule, relative to higher bandwidths, does not apply:
        # a lower bandwidth tracks less tightly by design)
        if not check(make(f_n))["ok"]:
            return None
        g = make(f_n)
        return rejection_objective(g), f_n, g

    f_cap = dm.f_cap  # an identified model: not past the rules' resonance bound (module docstring)
    best = None
    combos = [(fa, rl) for fa in ((1.0,) if r.a_forced else _A_FACTORS)
              for rl in ((None,) if r.damping_forced else _RHO_L)]
    for a_fac, rl in combos:
        cand = search(r.a * a_fac, r.rho_l if rl is None else rl, _AUTO_FACTORS)
        if cand is not None and (best is None or cand[0] > best[0]):
            best = cand
    if best is None and not r.a_forced:
        best = search(0.4 * r.a_rule, r.rho_l, _AUTO_FACTORS[:4])
    if best is None and not r.damping_forced:
        best = search(r.a if r.a_forced else 0.4 * r.a_rule, 0.25, (0.25, 0.4, 0.55, 0.7))
    if best is None:
        if forced:
            raise DesignError(f"no stable sampled loop on the design model at fs = {fs:g} Hz with the forced options"
                              f"{_describe_forced(forced)} (bandwidths from {0.25 * r.f_rule:.4g} Hz tried)")
        # nothing passed on the design model: a design that saturates or diverges there is no design
        f1 = r.w1 / (2 * math.pi)
        raise DesignError(
            f"no stable AISMC design at fs = {fs:g} Hz for this model: every bandwidth from {0.25 * r.f_rule:.4g} Hz "
            f"saturated or diverged on the design model. The loop lag tau_loop = {dm.tau_loop * 1e6:.0f} us (1.5 samples "
            f"+ the model's I/O lag) is {r.w1 * dm.tau_loop:.2f} rad at the first resonance f1 = {f1:.4g} Hz, too much "
            f"for the model-based cancellation of the stiffness (on the twin the design works from about 8 kHz, "
            f"1.55 rad); use a higher sampling rate, or a baseline controller (pid, smc) at this rate")
    _, f_n, g_best = best
    _check_fixed_time(g_best, stage, seed, forced)
    return g_best


#: every rule option with its default (the learning design reads them all)
_RULE_DEFAULTS = {n: p.default for n, p in inspect.signature(aismc_rules).parameters.items()
                  if p.kind is inspect.Parameter.KEYWORD_ONLY}


def _learning_design(model, kw: dict) -> AISMCGains:
    """``design_aismc(model, **kw, purpose="learning")`` (see the module docstring)"""
    if kw["variant"] != "robust":
        raise ParameterError(f"purpose='learning' shapes the robust design's loop; got variant={kw['variant']!r} "
                             "(as-written is METHOD §3.8 literally)")
    shaped = dict(kw)
    if kw["zeta"] is None:
        shaped["zeta"] = LEARNING_ZETA
    if kw["rho_l"] is None and kw["l0"] is None:
        shaped["rho_l"] = LEARNING_RHO_L
    if kw["lag_compensation"] is None:
        fs = real("fs", kw["fs"], low=FS_DESIGN_RANGE[0], high=FS_DESIGN_RANGE[1])
        shaped["lag_compensation"] = LEARNING_LAG_FRACTION * design_model(model, fs, kw["axis"]).tau_loop
    if kw["bandwidth"] is None and kw["auto"] is True:
        track = _search_design(model, **kw)   # the tracking design: its bandwidth and boundary-layer gain
        shaped["bandwidth"] = track.f_n
        if kw["a"] is None:
            shaped["a"] = track.a
    try:
        g = _search_design(model, **shaped)
    except DesignError as exc:
        raise DesignError(f"purpose='learning' (zeta {shaped['zeta']}, rho_l {shaped['rho_l']}, lag prediction "
                          f"{shaped['lag_compensation'] * 1e6:.4g} us): {exc}") from None
    return g.replace(purpose="learning")


def _describe_forced(forced: dict) -> str:
    return "" if not forced else " and " + ", ".join(f"{k}={v:g}" for k, v in forced.items())


def _check_fixed_time(g: AISMCGains, stage: Stage, seed: int, forced: dict) -> None:
    """the fixed-time mode must not destabilise the start of the run (checked on the design model)"""
    if g.mode != "fixed-time":
        return
    r = loop_check(g, stage, seed=seed)
    if not r["ok"]:
        raise DesignError(f"the fixed-time gain table (T_f = {g.T_f * 1e3:g} ms, tau_min = {g.tau_min * 1e3:g} ms) gives an "
                          f"unstable start on the design model at fs = {g.fs:g} Hz: {r['reason']}; increase tau_min or T_f")


@dataclass(frozen=True)
class RobustDesignReport:
    """what the scenario design measured (RMS over the last half, per mille of the reference range)"""

    uncertainty: str
    """the uncertainty set's text"""
    draws: int
    """number of scenario plants"""
    seed: int
    """the scenario seed they were drawn with"""
    median: float
    """median RMS over the scenario plants [per mille]"""
    worst: float
    """worst RMS over them [per mille]"""
    nominal: float
    """RMS on the nominal plant [per mille]"""
    n_tripped: int
    """scenario plants on which the supervisor tripped"""
    stiffness_range: tuple
    """(lowest, highest) stiffness factor survived alone (grid points; 1.0 if none)"""
    mass_max: float
    """largest mass factor survived alone (grid point; 1.0 if none)"""
    chosen: dict
    """the chosen candidate: k_window [Hz], k_adapt [1/s], f_n [Hz]"""

    def rows(self) -> list[tuple[str, str, str]]:
        """(name, value, unit) rows for the design summary"""
        lo, hi = self.stiffness_range
        return [("robustness set", f"{self.uncertainty} ({self.draws} draws, seed {self.seed}, design stage)", ""),
                ("measured median / worst RMS over the set", f"{self.median:.3g} / {self.worst:.3g}", "per mille"),
                ("supervisor trips over the set", str(self.n_tripped), ""),
                (f"stiffness deviation survived alone (RMS <= {SURVIVE_PERMILLE:g})",
                 f"{100 * (lo - 1):+.0f} % to {100 * (hi - 1):+.0f} %", ""),
                (f"mass deviation survived alone (RMS <= {SURVIVE_PERMILLE:g})", f"up to {100 * (self.mass_max - 1):+.0f} %", "")]


def _errors(gains, plants, realism, seed):
    res = simulate_batch(plants, AISMC(gains), reference=multi_reference(), duration=_DURATION, fs=gains.fs,
                         realism=realism, seed=seed, raise_on_failure=False)
    n0 = res.x.shape[0] // 2
    r = res.r[n0:]
    e = 1000 * np.sqrt(np.mean((res.x[n0:] - r[:, None]) ** 2, axis=0)) / float(np.ptp(r))
    e = np.where(res.status[0] == 0, e, np.inf)
    return e, np.asarray(res.tripped)


def robust_aismc(model, *, uncertainty=None, draws: int = 32, scenario_seed: int = 1, fs: float = 20000.0,
                 axis: str = "x", **design_kw):
    """``(gains, RobustDesignReport)``: the scenario-based design of the module docstring.

    ``model``, ``fs``, ``axis`` and ``design_kw``: as :func:`design_aismc`
    (options forced there, e.g. ``k_adapt``, are not searched). ``uncertainty``: an
    :class:`~piezostage.scale.Uncertainty`, its text or None (the default set); ``draws`` scenario
    plants of ``scenario_seed``.
    """
    unc = as_uncertainty(uncertainty)
    draws = integer("draws", draws, low=1)
    scenario_seed = integer("scenario_seed", scenario_seed, low=0)
    base = _search_design(model, fs=fs, axis=axis, **design_kw)
    dm = design_model(model, base.fs, axis)
    nominal, realism = dm.params, dm.stage.realism
    unc.check_nominal(nominal)
    plants = [unc.draw(nominal, scenario_seed, b) for b in range(draws)]
    noise_seed = design_kw.get("seed", 0)
    nom_ref = _errors(base, [nominal], realism, noise_seed)[0][0]
    searched = base.k_adapt > 0 and design_kw.get("k_adapt") is None and design_kw.get("bandwidth") is None
    best = None
    if searched:
        for f_fac in F_FACTORS:
            if f_fac > 1.0 and base.f_n * f_fac > dm.f_cap:
                continue  # not past the rules' resonance bound (module docstring)
            for kw in K_WINDOWS_HZ:
                for ka in K_ADAPTS:
                    g = base.replace(k_window=2 * math.pi * kw, k_adapt=ka, f_n=base.f_n * f_fac)
                    e, _ = _errors(g, [nominal] + plants, realism, noise_seed)
                    if not e[0] <= NOMINAL_SLACK * nom_ref:
                        continue
                    key = (float(np.max(e[1:])), float(np.median(e[1:])))
                    if best is None or key < best[0]:
                        best = (key, g)
    gains = base if best is None else best[1]
    return gains, robustness_report(gains, model, uncertainty=unc, draws=draws, scenario_seed=scenario_seed, axis=axis,
                                    seed=noise_seed)


def robustness_report(gains, model, *, uncertainty=None, draws: int = 32, scenario_seed: int = 1, axis: str = "x",
                      seed: int = 0) -> RobustDesignReport:
    """measure an AISMC design ``gains`` on the design stage of ``model`` (as :func:`robust_aismc`, without
    the search): median / worst over ``draws`` plants of ``uncertainty`` (None: the default set) and the
    largest single stiffness and mass deviations it survives; the plants drawn with ``scenario_seed`` around
    the nominal parameters of ``axis``; ``seed`` fixes the sensor noise"""
    unc = as_uncertainty(uncertainty)
    draws = integer("draws", draws, low=1)
    scenario_seed = integer("scenario_seed", scenario_seed, low=0)
    dm = design_model(model, gains.fs, axis)
    nominal, realism = dm.params, dm.stage.realism
    unc.check_nominal(nominal)
    plants = [unc.draw(nominal, scenario_seed, b) for b in range(draws)]
    e, tripped = _errors(gains, [nominal] + plants, realism, seed)
    grid = [{"k": f} for f in _STIFF + _STIFF_UP] + [{"m": f} for f in _MASS]
    dev, dtrip = _errors(gains, [_scaled(nominal, c) for c in grid], realism, seed)
    ok = (dev <= SURVIVE_PERMILLE) & ~dtrip

    def reach(key, factors):
        last = 1.0
        for f in factors:
            if not ok[grid.index({key: f})]:
                break
            last = f
        return last

    return RobustDesignReport(
        uncertainty=_text(unc), draws=draws, seed=scenario_seed, median=float(np.median(e[1:])),
        worst=float(np.max(e[1:])), nominal=float(e[0]), n_tripped=int(np.sum(tripped[1:])),
        stiffness_range=(reach("k", _STIFF), reach("k", _STIFF_UP)), mass_max=reach("m", _MASS),
        chosen={"k_window_hz": gains.k_window / (2 * math.pi), "k_adapt": gains.k_adapt, "f_n": gains.f_n})


def _text(unc) -> str:
    return ",".join(f"{k}={v.spread:g}:{v.distribution}" for k, v in unc.spreads.items())


def design_aismc(model, *, auto: bool = True, seed: int = 0, purpose: str = "tracking", uncertainty=None,
                 **options) -> AISMCGains:
    """Design the AISMC for ``model`` at the sampling rate ``fs`` [Hz] (``ps.design_aismc``).

    Every keyword but ``auto``, ``seed``, ``purpose`` and ``uncertainty`` is a rule option, as
    :func:`~piezostage.controllers.design.aismc_rules` (every keyword the same): ``model`` a StageParams,
    Stage or identified model, ``bandwidth`` f_n [Hz], the other :class:`AISMCGains` parameters,
    ``variant`` "robust" or "as-written". ``auto`` chooses the bandwidth, the boundary-layer gain a and rho_l by simulation
    (the module docstring; a few seconds, most of it the one-off compilation); ``auto=False`` returns
    the rule design without simulating, as does ``variant="as-written"``. ``seed`` fixes the
    design-time noise. ``purpose``: "tracking" (default: the feedback tracks the reference) or "learning"
    (a learned feedforward tracks, :func:`piezostage.learning.learn`): the tracking design's bandwidth and
    boundary-layer gain with the loop shaped to pass less sensor noise, zeta = 0.85, rho_l = 0.35,
    tau_p = 0.85 tau_loop unless given (see the module docstring; robust variant only). The gains
    record it (``AISMCGains.purpose``). With ``uncertainty`` (an :class:`~piezostage.scale.Uncertainty`, its text, or
    ``"default"`` for :data:`~.robustness.DEFAULT_UNCERTAINTY`) the scenario-based design
    :func:`robust_aismc` on that set (its report: :func:`robust_aismc`).
    """
    if uncertainty is None:
        return _search_design(model, auto=auto, seed=seed, purpose=purpose, **options)
    if isinstance(uncertainty, str) and uncertainty.strip().lower() == "default":
        uncertainty = DEFAULT_UNCERTAINTY
    return robust_aismc(model, uncertainty=uncertainty, auto=auto, seed=seed, purpose=purpose, **options)[0]


def _signature():
    """the rules' keywords with ``auto`` and ``seed`` before ``variant``, ``purpose`` after them (the order of
    the design before the rules had their own function) and ``uncertainty`` last"""
    K = inspect.Parameter.KEYWORD_ONLY
    rules = list(inspect.signature(aismc_rules).parameters.values())
    at = [p.name for p in rules].index("variant")
    extra = [inspect.Parameter("auto", K, default=True, annotation="bool"),
             inspect.Parameter("seed", K, default=0, annotation="int")]
    params = rules[:at] + extra + rules[at:] + [inspect.Parameter("purpose", K, default="tracking", annotation="str"),
                                                inspect.Parameter("uncertainty", K, default=None)]
    return inspect.Signature(params, return_annotation="AISMCGains")


design_aismc.__signature__ = _signature()

provide("aismc", design=design_aismc)
