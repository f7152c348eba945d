"""Frequency-domain tools (issue 13 items 1-4): accuracy of the FRF, the linearisation and the margins.

    python benchmarks/bench_frequency.py            # all sections (about a minute alone)
    python benchmarks/bench_frequency.py --quick    # fewer amplitudes and controllers

Sections (every number printed is computed here, nothing is typed in):

1. ``linearize()`` of the twin's nominal model: the largest relative distance of its poles to the
   hand-derived ones (mechanics m s^2 + c s + k + beta0 sigma0, 3 kHz amplifier, 10 kHz sensor,
   4.2 kHz second mode), and of the sampled model to the simulator on a linear stage.
2. The FRF estimators on a simulated LTI system (1.2 kHz resonance, zeta 0.03, 2 kHz lag, ZOH at
   10 kHz, output noise) against ``control.frequency_response``: worst |dB| and |deg| where the
   coherence exceeds 0.95, for Welch H1 (127 segments), the per-period estimate and the LPM.
3. The twin's FRF from a broadband record (bias 2 V, hysteresis erasure, Schroeder multisine
   5 Hz-6 kHz, 8 periods of 0.2 s, all realism items and the parameter mismatch on): the first
   resonance and its damping against the linearised simulated plant, and the 4.2 kHz mode, at
   several multisine amplitudes (the hysteresis adds damping in proportion to the amplitude).
4. Margins of the linearised sampled loop against those measured on the twin by a multisine
   injected at the plant input (random-odd lines, 5 periods of 0.4 s), for each controller
   designed for the twin, and the time each takes.
5. What a notch buys the PID (B1): the largest K_I meeting METHOD's B1 constraints (GM >= 6 dB,
   PM >= 45 deg, Ms <= 2 at the saturated, small-signal and after-reversal stiffness of the nominal
   model, 20 um) without and with an ideal notch at the nominal small-signal resonance
   (``notches_for`` on the model's modes), then the true twin's margins and multi-frequency
   tracking error (e_rms over the last 0.5 s, per mille of the range) of each.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import time
import warnings

import control as ct
import numpy as np

import piezostage as ps
from piezostage.analysis import estimate_frf, find_resonances, linearize, loop_analysis
from piezostage.deploy import measure_loop
from piezostage.signals import FRFExcitation, multisine


def section_linearize():
    tw = ps.digital_twin()
    lp = linearize(tw)
    p, r = tw.x, tw.realism
    k_ss = p.k + p.beta0 * p.sigma0
    w2 = 2 * math.pi * r.mode2_freq
    hand = np.concatenate([np.roots([p.m, p.c, k_ss]), [-2 * math.pi * r.amp_bandwidth, -2 * math.pi * r.sensor_bandwidth],
                           np.roots([1.0, 2 * r.mode2_zeta * w2, w2 * w2])])
    a, b = np.sort_complex(lp.poles()), np.sort_complex(hand)
    print("## 1. linearize() of the twin's nominal model\n")
    print(f"largest relative pole distance to the hand-derived model: {np.max(np.abs(a - b) / np.abs(b)):.2e} (target <= 1e-9)")
    lin = ps.StageParams(beta0=0.0, beta1=0.0, b=45.0, psi=(0.0, 0.0, 0.0))
    st = ps.Stage(x=lin, realism=ps.Realism.ideal().replace(delay_samples=1, amp_bandwidth=3e3, sensor_bandwidth=10e3,
                                                             mode2_kappa=0.01))
    u = 3.0 + 0.2 * np.random.default_rng(1).standard_normal(4000)
    for sub in (10, 40):
        res = ps.simulate(st, excitation=u, duration=0.2, fs=20e3, substeps=sub)
        y = ct.forced_response(linearize(st, fs=20e3).to_discrete(20e3), T=np.arange(u.size) / 20e3, U=u).outputs
        print(f"sampled model (exact ZOH + delay) vs simulate(substeps={sub}) on a linear stage: "
              f"{np.max(np.abs(y - res.y[:, 0])) / np.max(np.abs(res.y[:, 0])):.2e} of the peak (RK4 truncation)")
    print()


def section_lti():
    fs = 10e3
    w = 2 * np.pi * 1200.0
    G = ct.c2d(ct.tf([2 * w * w], [1, 2 * 0.03 * w, w * w]) * ct.tf([1], [1 / (2 * np.pi * 2e3), 1]), 1 / fs, "zoh")
    rng = np.random.default_rng(0)
    n = 2 ** 17
    u = rng.standard_normal(n)
    noise = 0.2 * rng.standard_normal(n)
    y = ct.forced_response(G, T=np.arange(n) / fs, U=u).outputs + noise
    ms = multisine(f_min=5.0, f_max=4000.0, rms=1.0, period=0.2, phases="schroeder")
    t = np.arange(12 * 2000) / fs
    up = ms(t)
    yp = ct.forced_response(G, T=t, U=up).outputs + 0.2 * rng.standard_normal(t.size)
    short = slice(0, 4096)
    yl = ct.forced_response(G, T=np.arange(4096) / fs, U=u[short]).outputs + 1e-3 * rng.standard_normal(4096)
    print("## 2. FRF estimators on a simulated LTI system vs control.frequency_response\n")
    print("| estimator | record | lines with coherence > 0.95 | worst |dB| there | worst |deg| there | 95th pct |dB| | median |dB| |")
    print("|---|---|---|---|---|---|---|")
    for name, (uu, yy, kw) in {"Welch H1 (2048-sample Hann, 127 segments)": (u, y, dict(nperseg=2048)),
                               "per-period (12 periods of 0.2 s, transient removed)": (up, yp, {}),
                               "LPM (4096 samples, degree 2)": (u[short], yl, dict(method="lpm"))}.items():
        frf = estimate_frf(uu, yy, fs=fs, **kw)
        ok = frf.coherence > 0.95
        ref = ct.frequency_response(G, 2 * np.pi * frf.f[ok]).complex.ravel()
        r = frf.H[ok] / ref
        db, deg = np.abs(20 * np.log10(np.abs(r))), np.abs(np.degrees(np.angle(r)))
        print(f"| {name} | {uu.size} samples | {ok.mean() * 100:.0f} % | {db.max():.3f} | {deg.max():.2f} | "
              f"{np.percentile(db, 95):.3f} | {np.median(db):.4f} |")
    print("\n(target: within 0.5 dB / 3 deg where the coherence > 0.95. The coherence is that of one segment or one "
          "period; the estimate's own error falls with the number of averages, so the bound at coherence 0.95 holds "
          "for Welch's 127 segments but not for 11 periods, where the worst of ~1000 lines near the threshold is off "
          "by about 1 dB)\n")


def section_twin(quick: bool):
    tw = ps.digital_twin()
    fs = 20e3
    print("## 3. The twin's FRF from a broadband record (all realism items, mismatch on)\n")
    print("| multisine RMS | first mode f [Hz] (model) | error | zeta (model) | error | 2nd mode f [Hz] | zeta | modes found |")
    print("|---|---|---|---|---|---|---|---|")
    for rms in ((0.003,) if quick else (0.002, 0.003, 0.005, 0.01)):
        ms = multisine(f_min=5, f_max=6000, rms=rms, period=0.2, offset=2.0, phases="schroeder", crest_iterations=30, fs=fs)
        ex = FRFExcitation(ms, ramp=0.02, erase=0.8, erase_time=0.1, erase_frequency=300.0)
        res = ps.simulate(tw, excitation=ex, duration=ex.start + 8 * 0.2, fs=fs, seed=3)
        frf = estimate_frf(res.u[:, 0], res.y[:, 0], fs=fs)
        x0 = float(np.mean(res.y[int(ex.start * fs):, 0]))
        model = linearize(tw, true=True, x0=x0, delay_samples=0).modes()[0]
        found = find_resonances(frf)
        first = min(found, key=lambda r: abs(r.f_hz - model["f_hz"]))
        second = [r for r in found if abs(r.f_hz - 4200) < 42]
        s2 = f"{second[0].f_hz:.1f} | {second[0].zeta:.4f}" if second else "not found | -"
        print(f"| {rms * 1e3:g} mV | {first.f_hz:.2f} ({model['f_hz']:.2f}) | {100 * (first.f_hz / model['f_hz'] - 1):+.3f} % | "
              f"{first.zeta:.5f} ({model['zeta']:.5f}) | {100 * (first.zeta / model['zeta'] - 1):+.1f} % | {s2} | {len(found)} |")
    print("\n(targets: first resonance within 1 %, damping within 10 %, the 4.2 kHz mode found)\n")


def section_margins(quick: bool):
    tw = ps.digital_twin()
    designs = {"pid": lambda: ps.PID(ps.design_pid(tw)), "aismc": lambda: ps.AISMC(ps.design_aismc(tw))}
    if not quick:
        designs.update({"smc": lambda: ps.SMC(ps.design_smc(tw)), "smc-pi": lambda: ps.SMCPI(ps.design_smc_pi(tw))})
    print("## 4. Margins: linearised sampled loop vs measured on the twin (5 mV RMS at the plant input)\n")
    print("| controller | GM lin / meas [dB] | PM lin / meas [deg] | Ms lin / meas | bandwidth lin / meas [Hz] | "
          "linearisation | lin time [s] | measurement time [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for name, make in designs.items():
        ctl = make()
        t0 = time.perf_counter()
        la = loop_analysis(ctl, tw, true=True)
        t1 = time.perf_counter()
        me = measure_loop(ctl, tw, amplitude=5e-3, seed=1)
        t2 = time.perf_counter()
        a, b = la.margins, me.margins
        lin = "exact" if la.controller.exact else f"kink {100 * la.controller.disagreement:.1f} %"
        print(f"| {name} | {a.gain_margin_db:.2f} / {b.gain_margin_db:.2f} | {a.phase_margin_deg:.2f} / {b.phase_margin_deg:.2f} | "
              f"{a.peak_sensitivity:.3f} / {b.peak_sensitivity:.3f} | {a.bandwidth_hz:.1f} / {b.bandwidth_hz:.1f} | {lin} | "
              f"{t1 - t0:.2f} | {t2 - t1:.2f} |")
    print("\n(target for PID: within 1 dB and 5 deg)\n")


def section_notch(quick: bool):
    from piezostage.analysis import apply_notch, notches_for

    tw = ps.digital_twin()
    p = tw.x
    zs = p.z_sat
    branches = [linearize(tw, x0=20e-6, direction=d, z0=z) for d, z in ((1, zs), (0, 0.0), (-1, zs))]

    def meets(g):
        for b in branches:
            la = loop_analysis(ps.PID(g), b, n_points=800)
            m = la.margins
            if not (la.stable and m.gain_margin_db >= 6 and m.phase_margin_deg >= 45 and m.peak_sensitivity <= 2):
                return False
        return True

    def max_ki(make):
        lo, hi = 1e5, 1e10
        while hi / lo > 1.01:
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if meets(make(mid)) else (lo, mid)
        return lo

    print("## 5. What a notch buys the PID (B1)\n")
    print("| PID | largest K_I [V/(m s)] | ratio | true twin: GM [dB] / PM [deg] / Ms | multi e_rms [per mille] |")
    print("|---|---|---|---|---|")
    base = max_ki(lambda ki: ps.PIDGains(fs=20e3, ki=ki, feedforward=p))
    rows = [("no notch", None)] + [(f"ideal notch, width {w:g}", w) for w in ((1.0,) if quick else (0.3, 0.6, 1.0))]
    for name, width in rows:
        if width is None:
            g = ps.PIDGains(fs=20e3, ki=base, feedforward=p)
        else:
            n = notches_for(branches[1].modes()[:1], fs=20e3, width=width)[0]
            g = apply_notch(ps.PIDGains(fs=20e3, ki=max_ki(lambda ki: apply_notch(ps.PIDGains(fs=20e3, ki=ki, feedforward=p), n)),
                                        feedforward=p), n)
        la = loop_analysis(ps.PID(g), tw, true=True)
        res = ps.simulate(tw, controller=ps.PID(g), reference=ps.multi_reference(), duration=0.75, seed=1)
        w = res.t >= 0.25
        e = res.error[w, 0]
        erms = math.sqrt(float(np.mean(e * e))) / float(np.ptp(res.r[w, 0])) * 1e3
        m = la.margins
        print(f"| {name} | {g.ki:.4g} | {g.ki / base:.2f} | {m.gain_margin_db:.2f} / {m.phase_margin_deg:.1f} / "
              f"{m.peak_sensitivity:.2f} | {erms:.2f} |")
    print()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sections", default="linearize,lti,twin,margins,notch")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"# bench_frequency {datetime.datetime.now():%Y-%m-%d %H:%M}, load average {os.getloadavg()[0]:.1f}\n")
    sec = args.sections.split(",")
    if "linearize" in sec:
        section_linearize()
    if "lti" in sec:
        section_lti()
    if "twin" in sec:
        section_twin(args.quick)
    if "margins" in sec:
        section_margins(args.quick)
    if "notch" in sec:
        section_notch(args.quick)


if __name__ == "__main__":
    main()
