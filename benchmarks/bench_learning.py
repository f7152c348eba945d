"""Learning feedforward (issue 12): the must-show figures, on the full twin at 20 kHz.

    python benchmarks/bench_learning.py            # all sections (a few minutes alone)
    python benchmarks/bench_learning.py --quick    # 8 Monte Carlo plants instead of 32, 20 trials instead of 50
    python benchmarks/bench_learning.py --only 7   # some sections (comma separated)

Every number printed is computed here. Learning: model-inverse ILC on the reference (the linearised
closed loop's regularised inverse, zero-phase Q-filter at 600 Hz, gain 1 decreasing as 1/(j+1) to 0.1
(constant 1 for PID and on the raster, Q at 1500 Hz there), the twin's 10 kHz sensor lag shaping the
reading's target unless said otherwise), 3 periods per trial,
learning from the last 2. Errors: RMS over the last 2 periods of each trial, per mille of the
reference range, on the true displacement (and on the reading where said). On multi the AISMC's
trials let the loop settle from rest for the periods ``settling_periods`` finds (its slow stiffness
estimate and integral drift over seconds; a drift left in the learning periods is not repetitive),
then learn from (and measure the RMS over) 4.

The AISMC under learning is the learning design, ``design_aismc(twin, purpose="learning")``: the
tracking design's bandwidth and boundary-layer gain with the loop shaped to pass less sensor noise
(zeta = 0.85, rho_l = 0.35, lag prediction 0.85 tau_loop; piezostage.controllers.design), since the
learned feedforward does the tracking; section 1 also runs the default (tracking) design beside it.

1. AISMC (learning design) + learning on multi: trials 0, 4, 10; the same with the default (tracking)
   design; the repetitive / non-repetitive parts of the learned feedforward's error over 8 noise
   draws, for both; and without the sensor bandwidth: the reading's error after 10 trials.
2. PID + learning on multi: the ratio of the error without learning to that after 10 trials; the same
   with the feedforward added to the controller's output (``adds_to="u"``, a voltage) instead of
   the reference.
3. Raster, 50 Hz lines, 30 um (fast axis): image-region RMS (central 80 % of each line) without
   learning for each controller family (the AISMC's tracking and learning designs), and with 10
   trials of learning; each trial lets the loop
   settle from rest for 10 lines (200 ms) and learns from the next 2 (a start-up transient that
   outlives the settle periods is not repetitive: with 1 settle line it left 16-25 nm of
   line-to-line deviation under the baselines). The inverse's response is refined from the trials
   (``model_update="secant"``): the linearisation is off near the resonance, which the true plant has
   at 1063 Hz (the model at 1130) and which the raster's 19th-23rd harmonics sit on.
4. 50 trials of AISMC (learning design) + learning on multi: the largest ratio of a trial's error to the best before it
   (from trial 5 on).
5. Robust learning: the learning filter from the nominal model (AISMC learning design), trials on 32 plants with m, k, beta0
   drawn uniformly within +-20 %: each plant's error after 10 trials over its own best. Each plant's
   trials settle for the periods ``settling_periods`` measures on that plant (a user measures it on
   the stage; the perturbed loops settle in 1-60 periods, where the nominal one takes 6).
6. Repetitive control (online, no trials): benchmarks/bench_repetitive.py (multi, AISMC and PID with and
   without the repetitive stage, 20 periods; its C export bit-identical).
7. Through the PI GCS bridge (issue 15): learn() driving ps.deploy.pi.PIStage on the virtual GCS
   controller (serve-gcs in this process, lockstep; the twin under its plain PID servo), multi, 10
   trials, learning from the last of 2 periods; the reading's error (the bridge has no true
   displacement); then the learned reference uploaded to the wave table and played by the
   controller's own generator.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

import piezostage as ps
from piezostage import learning as L

FS = 20e3


def options(**kw):
    base = dict(gain=1.0, gain_min=0.1, q_cutoff=600.0, sensor_bandwidth=10e3)
    base.update(kw)
    return L.ILCOptions(**base)


def run(plant, ctrl, ref, trials, *, response, seed=0, **kw):
    return L.learn(L.TwinTrials(plant, ctrl, seed=seed), ref, trials=trials, options=options(**kw), response=response)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="", help="sections to run, e.g. 1,7 (default: all)")
    args = ap.parse_args()
    only = {int(v) for v in args.only.split(",") if v.strip()}

    def want(k):
        return not only or k in only
    t_all = time.perf_counter()
    twin = ps.digital_twin()
    multi = ps.multi_reference()
    ras = ps.raster_reference(50.0, range=30e-6)
    tracking = ps.AISMC(ps.design_aismc(twin, fs=FS))
    aismc = ps.AISMC(ps.design_aismc(twin, fs=FS, purpose="learning"))   # the learned feedforward tracks
    designs = {"aismc": tracking, "aismc-learning": aismc,
               "pid": ps.PID(ps.design_pid(twin, fs=FS, kd=0.0, notch=False)),  # METHOD B1
               "smc": ps.SMC(ps.design_smc(twin, fs=FS)), "smc-pi": ps.SMCPI(ps.design_smc_pi(twin, fs=FS))}
    pid = designs["pid"]
    T_a = L.closed_loop_response(aismc, twin, y0=20e-6)
    T_p = L.closed_loop_response(pid, twin, y0=20e-6)
    # how long the AISMC loop takes to settle from rest on multi (its stiffness estimate and integral are slow)
    settle_a = L.settling_periods(L.TwinTrials(twin, aismc), multi, max_periods=80) if (want(1) or want(4)) else 1
    ms = dict(periods=settle_a + 4, settle=settle_a)

    def floor(ctrl, ff, P, S):
        """the learned feedforward ``ff`` in 8 trials of other noise draws: (total, repetitive, non-repetitive)
        RMS of the true error [per mille]; the non-repetitive part (the spread over the draws) is the sensor
        noise through the feedback, with the ADC step it dithers: the floor no feedforward removes"""
        one = L.reference_period(multi, FS)
        ex = np.array([L.TwinTrials(twin, ctrl, seed=700 + s).run_trial(one + ff.values, cycles=P).x[S * one.size:]
                       - np.tile(one, P - S) for s in range(8)])
        mean = ex.mean(axis=0)
        non2 = float(np.mean((ex - mean) ** 2)) * 8 / 7
        pm = 1e3 / np.ptp(one)
        return (np.sqrt(np.mean(ex ** 2)) * pm, np.sqrt(max(np.mean(mean ** 2) - non2 / 8, 0.0)) * pm, np.sqrt(non2) * pm)

    if want(1):
        print("1. AISMC + learning, multi (true displacement, per mille RMS)")
        g = aismc.gains
        print(f"   learning design (purpose='learning'): f_n {g.f_n:.4g} Hz, zeta {g.zeta:g}, p_o {g.p_o / (2 * np.pi):.4g} Hz, "
              f"a {g.a:.4g} 1/s, l0 {g.l0:.4g}, lag prediction {g.lag_compensation * 1e6:.4g} us")
        res = run(twin, aismc, multi, 10, response=T_a, **ms)
        e = res.column("e_rms_permille")
        print(f"   settle {settle_a} periods (settling_periods); rho = {res.rho:.3g}; trial 0: {e[0]:.4f}; after 4 trials: "
              f"{e[4]:.4f} (target <= 0.05); after 10: {e[10]:.4f} (target <= 0.04); trials 1-10: "
              f"{' '.join(f'{v:.4f}' for v in e[1:])}")
        tot, rep, non = floor(aismc, res.feedforward, ms["periods"], ms["settle"])
        print(f"   the learned feedforward in 8 trials of other noise draws: total {tot:.4f}, repetitive {rep:.4f}, "
              f"non-repetitive (the sensor noise through the feedback: the floor no feedforward removes) {non:.4f} per mille")
        settle_t = L.settling_periods(L.TwinTrials(twin, tracking), multi, max_periods=80)
        mt = dict(periods=settle_t + 4, settle=settle_t)
        res_t = run(twin, tracking, multi, 10, response=L.closed_loop_response(tracking, twin, y0=20e-6), **mt)
        et = res_t.column("e_rms_permille")
        tot, rep, non = floor(tracking, res_t.feedforward, mt["periods"], mt["settle"])
        print(f"   the default (tracking) design instead, settle {settle_t}: trial 0: {et[0]:.4f}; after 4: {et[4]:.4f}; "
              f"after 10: {et[10]:.4f}; trials 1-10: {' '.join(f'{v:.4f}' for v in et[1:])}; in 8 other draws: total "
              f"{tot:.4f}, repetitive {rep:.4f}, non-repetitive {non:.4f}")
        res_ns = run(twin, aismc, multi, 10, response=T_a, sensor_bandwidth=0.0, **ms)
        m = res_ns.column("e_measured_rms_permille")
        print(f"   sensor bandwidth not given: reading {m[0]:.4f} -> {m[10]:.4f} after 10 (target <= 0.10; noise floor "
              f"{2e-9 / np.ptp(L.reference_period(multi, FS)) * 1e3:.3f}); true {res_ns.column('e_rms_permille')[10]:.4f}")

    if want(2):
        print("2. PID + learning, multi")
        res = run(twin, pid, multi, 10, response=T_p, gain_min=None)
        e = res.column("e_rms_permille")
        print(f"   rho = {res.rho:.3g}; trial 0: {e[0]:.4g}; after 10: {e[10]:.4g}: {e[0] / e[10]:.0f}x lower (target >= 300x)")
        T_pu = L.closed_loop_response(pid, twin, y0=20e-6, adds_to="u")
        res = run(twin, pid, multi, 10, response=T_pu, gain_min=None, adds_to="u")
        e = res.column("e_rms_permille")
        print(f"   feedforward on the controller's output (adds_to='u'): rho = {res.rho:.3g}; trial 0: {e[0]:.4g}; after 10: "
              f"{e[10]:.4g}: {e[0] / e[10]:.0f}x lower; voltage learned {np.ptp(res.feedforward.values):.3g} V peak to peak")

    if want(3):
        print("3. Raster 50 Hz, 30 um, image region (central 80 %), true displacement")
        one = L.reference_period(ras.fast, FS)

        def image(t, r, x):
            return ras.metrics(t, x, r=r)
        for kind, ctrl in designs.items():
            T = L.closed_loop_response(ctrl, twin, y0=float(one.mean()))
            r = L.learn(L.TwinTrials(twin, ctrl), ras.fast, trials=10, response=T, metrics=image,
                        options=options(q_cutoff=1500.0, gain_min=None, periods=12, settle=10, model_update="secant"))
            row0, row = r.table[0], r.table[-1]
            print(f"   {kind:14s} without learning: {row0['image_e_rms_permille']:.4g} per mille ({row0['image_e_rms_nm']:.4g} nm), "
                  f"trace/retrace {row0['image_trace_retrace_rms_nm']:.4g} nm; with 10 trials: "
                  f"{row['image_e_rms_permille']:.4f} per mille ({row['image_e_rms_nm']:.3g} nm; target <= 0.1 per mille), "
                  f"trace/retrace {row['image_trace_retrace_rms_nm']:.3g} nm, line-to-line {row['image_line_dev_rms_nm']:.3g} nm")

    if want(4):
        n_long = 20 if args.quick else 50
        print(f"4. {n_long} trials, AISMC + learning, multi")
        res = run(twin, aismc, multi, n_long, response=T_a, **ms)
        e = res.column("e_rms_permille")
        growth = max(e[j] / e[: j + 1].min() for j in range(5, n_long + 1))
        print(f"   best {e.min():.4f}, last {e[-1]:.4f}, largest error over the best so far (trials 5-{n_long}): "
              f"{growth:.3f} (target <= 1.10)")

    if want(5):
        n_mc = 8 if args.quick else 32
        print(f"5. Robust learning: nominal learning filter, {n_mc} plants (m, k, beta0 within +-20 %), AISMC, 10 trials")
        rng = np.random.default_rng(12)
        ratios, finals, firsts, settles = [], [], [], []
        for b in range(n_mc):
            f = rng.uniform(0.8, 1.2, 3)
            p = twin.x
            q = dataclasses.replace(p, m=p.m * f[0], k=p.k * f[1], beta0=p.beta0 * f[2])
            plant = dataclasses.replace(twin, x=q)
            sp = L.settling_periods(L.TwinTrials(plant, aismc, seed=100 * b), multi, max_periods=80)   # on this plant
            settles.append(sp)
            r = run(plant, aismc, multi, 10, response=T_a, seed=100 * b, periods=sp + 4, settle=sp)
            e = r.column("e_rms_permille")
            ratios.append(e[-1] / e.min())
            finals.append(e[-1])
            firsts.append(e[0])
        ratios, gains = np.array(ratios), np.array(firsts) / np.array(finals)
        print(f"   settle {min(settles)}-{max(settles)} periods (settling_periods on each plant); "
              f"without learning {min(firsts):.3f}-{max(firsts):.3f}; after 10 trials {min(finals):.4f}-{max(finals):.4f} "
              f"per mille; final / own best: worst {ratios.max():.3f} (target < 2), all below 2: {bool(np.all(ratios < 2))}; "
              f"plants whose error fell >= 10x: {int(np.sum(gains >= 10))} of {n_mc} (the others: "
              f"{', '.join(f'{a:.3g} -> {b:.3g}' for a, b, g in zip(firsts, finals, gains) if g < 10) or 'none'})")

    if want(6):
        print("6. Repetitive control (benchmarks/bench_repetitive.py)")
        import bench_repetitive

        bench_repetitive.main(["--periods", "10" if args.quick else "20"])
    if want(7):
        print("7. Through the PI GCS bridge: learn() driving PIStage on the virtual controller (plain PID servo), multi")
        from piezostage.deploy import pi
        from piezostage.deploy.gcs import GCSServer, VirtualController

        vc = VirtualController(servo=ps.design_pid(twin, fs=FS, kd=0.0, notch=False), lockstep=True, seed=0)
        one = L.reference_period(multi, FS)
        T_vc = L.closed_loop_response(vc.servos[0], twin, y0=float(one.mean()))
        with GCSServer(vc, port=0) as srv, pi.PIStage(f"pi://127.0.0.1:{srv.port}", axis="1") as stage:
            t0 = time.perf_counter()
            res = L.learn(stage, multi, trials=10, response=T_vc,
                          options=L.ILCOptions(gain=1.0, q_cutoff=600.0, periods=2, settle=1))
            wall = time.perf_counter() - t0
            stage.upload_feedforward(multi, res.feedforward, cycles=2)
            stage.configure_recorder()
            stage.start(2)
            while stage.running():
                time.sleep(0.01)
            _, data = stage.read_record(2 * one.size)
            stage.stop()
        e = res.column("e_measured_rms_permille")
        played = np.sqrt(np.mean((data[one.size:, 1] * 1e-6 - one) ** 2)) / np.ptp(one) * 1e3
        print(f"   rho = {res.rho:.3g}; reading: trial 0: {e[0]:.4g}; after 10: {e[10]:.4g} per mille: {e[0] / e[10]:.0f}x "
              f"lower (target >= 10x); trials 1-10: {' '.join(f'{v:.3g}' for v in e[1:])}; {wall:.1f} s for 11 trials")
        print(f"   the learned reference in the wave table, played by the controller's generator: {played:.4g} per mille")
    print(f"total {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
