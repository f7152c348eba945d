"""An unseen stage whose hysteresis is not the paper's structure (issue 10, last must-show).

The stage: a 0.5 kg / 4.93 N/um platform (first resonance 500 Hz, 3 % damping), no
hysteresis-friction of Eq. (6) at all (beta0 = 0, no stiffness polynomial); its hysteresis is
input-side Prandtl-Ishlinskii (four play operators on the DAC voltage, 28 % of the input's weight)
with two-element creep, a 2.5 kHz second mode, amplifier and sensor lags, a two-sample delay,
3 nm noise, 16-bit converters, 10 kHz. What a user does with it:

1. record the seed's two excitations (paper-multi fitted, paper-sine validates, 1 s each);
2. identify an ``hfm`` model (``dynamics="full"``) from the records alone;
3. design AISMC and PID with defaults from that model;
4. track the multi-frequency reference (0.75 s, RMS over the last 0.5 s) on the stage as
   identified, and with a payload of +30 % of the moving mass mounted after identification.

    python benchmarks/bench_unseen_stage.py [--input-plays N] [--creep N] [--save M.json | --model M.json]

prints the identified invariants against the stage's, whether the record determines the fitted
resonance, and the RMS / max errors [per mille]. ``--input-plays N``: hfm with at most N input-side
play operators (``input_hysteresis="play"``: radii and weights fitted; the designed controllers invert them); ``--creep N``: N creep
lags (displacement-driven); ``--save``: write the identified model; ``--model``: skip the
identification and design from a saved model (the fit takes minutes). Then, to tell identification
from design, the same designs from the stage's own linear parameters, without and with its true
plays (what a perfect identification would give).
``tests/integration/test_unseen_stage.py`` runs the same pipeline (imports this file, TEST_OPTIONS).
"""

from __future__ import annotations

import time

import numpy as np

import piezostage as ps
from piezostage.identification import ESTIMATORS
from piezostage.models import Realism, Stage, StageParams

FS = 10e3

#: the platform: 500 Hz first resonance, no Eq. (6) hysteresis-friction
PLATFORM = StageParams(m=0.5, b=93.0, k=4.93e6, T=1.97, k_am=20.0, psi=(0.0, 0.0, 0.0), sigma0=1.0, sigma1=0.0,
                       beta0=0.0, beta1=0.0, beta2=0.0)
#: input-side play operators (radius [V], weight) and the rest of the realism
REALISM = Realism(noise_rms=3e-9, adc_bits=16, adc_range=150e-6, dac_bits=16, delay_samples=2, amp_bandwidth=2.0e3,
                  sensor_bandwidth=8e3, mode2_freq=2.5e3, mode2_zeta=0.015, mode2_kappa=0.01, coupling_xy=0.0,
                  creep_amplitude=0.03, creep_tau=(0.05, 0.8),
                  input_play=((0.25, 0.10), (0.6, 0.08), (1.2, 0.06), (2.0, 0.04)), mismatch=None)
STAGE = Stage(x=PLATFORM, realism=REALISM, name="unseen-pi-stage")
#: the payload mounted after identification: +30 % of the moving mass [kg]
PAYLOAD = 0.3 * PLATFORM.m
#: the estimator options of tests/integration/test_unseen_stage.py
TEST_OPTIONS = {"input_hysteresis": "play", "n_play": 6}


def record(excitation, seed: int, duration: float = 1.0):
    """(u [V], y [m]) of an open-loop record on the stage"""
    res = ps.simulate(STAGE, excitation=excitation, duration=duration, fs=FS, seed=seed)
    return res.u[:, 0].copy(), res.y[:, 0].copy()


def identify(**options):
    """the hfm model fitted to the paper-multi record (estimator ``options``), and its validation RMS
    on paper-sine [per mille]"""
    u, y = record(ps.paper_multi(), seed=1)
    est = ESTIMATORS["hfm"](dynamics="full", **options).fit(u, y, dt=1.0 / FS)
    uv, yv = record(ps.paper_sine(), seed=2)
    err = np.asarray(est.predict(uv), dtype=float).reshape(-1) - yv
    return est.model_, float(np.sqrt(np.mean(err**2)) / np.ptp(yv) * 1e3)


def track(ctrl, *, payload: float = 0.0, duration: float = 0.75, window: float = 0.5, seed: int = 7):
    """RMS and max error [per mille] of the multi-frequency reference over the last ``window`` s"""
    stage = STAGE.replace(realism=REALISM.replace(payload_mass=payload))
    res = ps.simulate(stage, controller=ctrl, reference=ps.multi_reference(), duration=duration, fs=FS, seed=seed)
    w = res.window(duration - window)
    e = res.error[w, 0]
    rng = np.ptp(res.r[w, 0])
    sat = float(np.mean((res.u[w, 0] <= PLATFORM.u_min + 1e-4) | (res.u[w, 0] >= PLATFORM.u_max - 1e-4)))
    return {"rms": float(np.sqrt(np.mean(e**2)) / rng * 1e3), "max": float(np.max(np.abs(e)) / rng * 1e3),
            "saturated": sat, "trip": res.trip_causes[0] and f"{res.trip_causes[0]} at {res.trip_time[0]:.4g} s"}


def designed(model) -> dict:
    """design AISMC and PID with defaults from ``model``, track with and without the payload;
    a design that fails is reported as its error"""
    out = {}
    for name, design, cls in (("aismc", ps.design_aismc, ps.AISMC), ("pid", ps.design_pid, ps.PID)):
        try:
            ctrl = cls(design(model, fs=FS))
        except ps.PiezostageError as exc:
            out[name] = f"{type(exc).__name__}: {exc}"
            continue
        for label, payload in (("as identified", 0.0), ("+30 % payload", PAYLOAD)):
            try:
                out[(name, label)] = track(ctrl, payload=payload)
            except ps.PiezostageError as exc:
                out[(name, label)] = f"{type(exc).__name__}: {exc}"
    return out


def pipeline(model=None, **options) -> dict:
    """identify (hfm estimator ``options``; or take ``model``), design with defaults, track with and
    without the payload"""
    t0 = time.perf_counter()
    if model is None:
        model, validation = identify(**options)
    else:
        uv, yv = record(ps.paper_sine(), seed=2)
        err = np.asarray(model.predict(uv), dtype=float).reshape(-1) - yv
        validation = float(np.sqrt(np.mean(err**2)) / np.ptp(yv) * 1e3)
    return {"model": model, "validation_permille": validation, "identify_s": time.perf_counter() - t0,
            **designed(model)}


def perfect_model(plays: bool):
    """the model a perfect identification would give: the stage's own linear parameters, its analogue lag
    as dead time, its noise, and (``plays``) its true input plays"""
    from piezostage.identification import IdentifiedModel

    return IdentifiedModel(family="hfm", params=PLATFORM, dynamics="full", dt=1.0 / FS,
                           dead_time=REALISM.io_lag_s(FS) - 1.5 / FS, noise_rms=REALISM.noise_rms,
                           input_play=REALISM.input_play if plays else ())


#: the set of stages around the unseen one for ``--draws`` (relative spreads, uniform)
SPREAD = "m=0.2:uniform,k=0.2:uniform,b=0.5:uniform,T=0.1:uniform"


def spread(model, draws: int, seed: int = 0) -> None:
    """the default AISMC and PID designed from ``model`` (and AISMC at a forced 200 Hz), each on ``draws``
    stages of SPREAD around the unseen one (its full realism), multi, 0.75 s, RMS over the last 0.25 s:
    median, q90, draws over 2.5 per mille and supervisor trips, and the correlation of a bad draw with the
    stage's force per volt per mass T/m (the loop gain)"""
    cands = {"aismc (default)": ps.AISMC(ps.design_aismc(model, fs=FS)),
             "aismc f_n 200 Hz": ps.AISMC(ps.design_aismc(model, fs=FS, bandwidth=200.0)),
             "pid (default)": ps.PID(ps.design_pid(model, fs=FS))}
    print(f"on {draws} stages of {SPREAD} (seed {seed}), multi 0.75 s, RMS over the last 0.25 s [per mille]:")
    for name, ctrl in cands.items():
        res = ps.scale.monte_carlo(ctrl, SPREAD, reference=ps.multi_reference(), duration=0.75, window=0.25,
                                   draws=draws, plant=STAGE, fs=FS, seed=seed)
        v = np.asarray(res.metrics["e_rms_permille"])
        bad = ~(v <= 2.5)
        gain = np.asarray(res.params["T"]) / np.asarray(res.params["m"]) / (PLATFORM.T / PLATFORM.m)
        corr = float(np.corrcoef(gain, bad)[0, 1]) if 0 < bad.sum() < bad.size else float("nan")
        f_n = f"f_n {ctrl.gains.f_n:.0f} Hz" if hasattr(ctrl.gains, "f_n") else ""
        print(f"  {name:18s}{f_n:14s} median {np.nanmedian(v):7.3g}  q90 {np.nanquantile(v, 0.9):7.3g}  "
              f"> 2.5: {int(bad.sum()):3d}/{draws}  tripped {int(np.sum(res.tripped)):3d}  "
              f"corr(bad, T/m) {corr:.2f}")


def _table(out: dict) -> None:
    print(f"  {'controller':10s} {'plant':16s} {'RMS [permille]':>15s} {'max [permille]':>15s} {'saturated':>10s}")
    for name in ("aismc", "pid"):
        if isinstance(out.get(name), str):
            print(f"  {name:10s} design failed: {out[name][:160]}")
            continue
        for label in ("as identified", "+30 % payload"):
            r = out[(name, label)]
            if isinstance(r, str):
                print(f"  {name:10s} {label:16s} {r[:120]}")
            else:
                print(f"  {name:10s} {label:16s} {r['rms']:15.3f} {r['max']:15.3f} {r['saturated']:10.3f}"
                      + (f"  supervisor trip: {r['trip']}" if r["trip"] else ""))
    for label in ("as identified", "+30 % payload"):
        a, p = out.get(("aismc", label)), out.get(("pid", label))
        if isinstance(a, dict) and isinstance(p, dict):
            print(f"  PID / AISMC ({label}): {p['rms'] / a['rms']:.2f}x")


def main() -> None:
    print(f"unseen stage: first resonance {PLATFORM.resonances_hz()['saturated']:.0f} Hz, "
          f"{REALISM.delay_samples}-sample delay, {FS / 1e3:g} kHz, input-side PI ({len(REALISM.input_play)} plays), "
          f"creep {REALISM.creep_amplitude:g}")
    import argparse

    ap = argparse.ArgumentParser(description="the unseen-stage pipeline of issue 10")
    ap.add_argument("--input-plays", type=int, default=0, help="input-side play operators of the hfm fit (0: none)")
    ap.add_argument("--creep", type=int, default=0, help="creep lags of the hfm fit (0: none)")
    ap.add_argument("--save", default=None, help="write the identified model to this MODEL.json")
    ap.add_argument("--model", default=None, help="design from this saved MODEL.json instead of identifying")
    ap.add_argument("--draws", type=int, default=0,
                    help=f"also run the designs on this many stages of the set {SPREAD} (0: none)")
    a = ap.parse_args()
    options = {}
    if a.input_plays:
        options.update(input_hysteresis="play", n_play=a.input_plays)
    if a.creep:
        options.update(creep=a.creep)
    if a.model:
        from piezostage.identification import load_model

        out = pipeline(model=load_model(a.model))
    else:
        out = pipeline(**options)
    model = out["model"]
    if a.save:
        model.save(a.save)
    inv, true = model.params.invariants(), PLATFORM.invariants()
    print(f"identified hfm {options or ''} in {out['identify_s']:.1f} s, validation (paper-sine) "
          f"{out['validation_permille']:.2f} per mille")
    for k in ("k/m", "c/m", "g_u/m", "beta0*sigma0/m", "sigma1"):
        print(f"  {k:16s} identified {inv[k]:.4g}   stage {true[k]:.4g}")
    p = model.params
    print(f"  {'g_u/k [um/V]':16s} identified {p.g_u / p.k * 1e6:.4g}   stage {PLATFORM.g_u / PLATFORM.k * 1e6:.4g}")
    if model.input_play:
        print("  input plays (radius V, weight):", ", ".join(f"({r:.3g}, {w:.3g})" for r, w in model.input_play),
              f"  stage: {REALISM.input_play}")
    res = model.provenance.get("resonance")
    if res:
        print(f"  resonance: {res['statement']}")
    print("designed from the identified model:")
    _table(out)
    if a.draws:
        spread(model, a.draws)
    # the same designs from the stage's own parameters (no hysteresis in the model: what a perfect
    # identification of the linear part would give), to tell identification from design
    for plays in (False, True):
        print(f"designed from the stage's own linear parameters and lag, {'with' if plays else 'without'} its "
              "true input plays:")
        _table(designed(perfect_model(plays)))


if __name__ == "__main__":
    main()
