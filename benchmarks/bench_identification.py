"""Identification benchmark (issue #3): prints the tables recorded in benchmarks/RESULTS.md.

    python benchmarks/bench_identification.py            # everything (about 5 minutes on 2 cores)
    python benchmarks/bench_identification.py twin bw    # only some sections: speed, twin, bwsys, bw, sweep, p885, v150, rate
    python benchmarks/bench_identification.py speed --anchor REF   # anchor commit (default: ANCHOR below)

Sections
--------
speed  the hfm fit on the study's 0.5 s paper-multi record (the full twin, as ``piezostage reproduce``
       records it) and the study's whole identification phase (``experiments.runner.identify``),
       timed side by side with the anchor (the code of commit ANCHOR, extracted by ``git archive``
       into a temporary folder); each side runs in its own subprocess, interleaved, best of 3 after
       a warm-up fit (numba's cache filled); the two fits' RMSE and identified invariants printed
twin   digital twin (ideal plant, 20 kHz): identifiable invariants recovered from noise-free records,
       and with 2 nm sensor noise the free-run prediction error on a fresh input vs 3x the noise RMS
bwsys  the same for a simulated Bouc-Wen system (benchmark's true parameters)
bw     Bouc-Wen benchmark training records (full 40960 samples): fit time, simulation RMSE on an
       own multisine (true parameters, 5-150 Hz, 50 N RMS, steady state) and on an own sine sweep
       from rest (40 N, 18 -> 52 Hz over 204 s)
sweep  a Bouc-Wen sine sweep made by the benchmark's recipe (input known at 750 Hz only, band-limited,
       20x RK4, 2-2-5 FIR decimation, from rest) predicted from its 750 Hz input by the model fitted
       on each training record; the input interpolation of this tree and of the one before
p885   measured PI P-885.91 identification record: RMSE / NRMSE of hfm, bouc-wen,
       prandtl-ishlinskii and the linear gain, hfm with creep, and ``--family auto`` (select_model),
       on the whole record and on held-out halves (fit on one half, predict the other); the
       candidates' validation errors of each auto fit
v150   the measured 150 V, 1 Hz record, likewise
rate   rate-dependent prandtl-ishlinskii on a simulated actuator whose loop widens with the rate
       (``testing.rate_kit_record``; the measured records are all at 1 Hz): fitted on one record at 1
       and 20 Hz, predicted at 1, 20, 50 and 100 Hz, beside the rate-independent operator; and on the
       same actuator without rate dependence (fixed radii, no lag): the fitted rate coefficient and
       select_model's choice

The held-out test sets (Bouc-Wen official tests, P-885 tracking record) are not used anywhere.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

import piezostage as ps
from piezostage.identification import BoucWenEstimator, HFMEstimator, estimator
from piezostage.identification import evaluate_model, fit_metrics, select_model
from piezostage.models.hysteresis import BoucWenOscillatorParams, simulate_oscillator
from piezostage.signals import Chirp, multisine

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
#: the anchor of the speed section: main before the faster fits (issue 13 item 6)
ANCHOR = "21dc86f8a71bbe142da59dd1804e8c631f26fc92"
FAMILIES = ("hfm", "bouc-wen", "prandtl-ishlinskii", "linear")


def rms(e) -> float:
    e = np.asarray(e)
    return float(np.sqrt(np.mean(e * e)))


def table(header, rows):
    w = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)]
    print("| " + " | ".join(str(h).ljust(n) for h, n in zip(header, w)) + " |")
    print("|" + "|".join("-" * (n + 2) for n in w) + "|")
    for r in rows:
        print("| " + " | ".join(str(c).ljust(n) for c, n in zip(r, w)) + " |")
    print()


# ------------------------------------------------------------------------------------------------
_TIMER = r"""
import json, sys, time
import numpy as np
from piezostage.identification import HFMEstimator
from piezostage.experiments.config import load_config
from piezostage.experiments import runner
d = np.load(sys.argv[1])
u, y, fs, seed = d["u"], d["y"], float(d["fs"]), int(d["seed"])
what = sys.argv[2]
t0 = time.perf_counter()
c0 = time.process_time()
if what == "fit":
    est = HFMEstimator(dynamics="full", seed=seed).fit(u, y, dt=1 / fs)
    out = {"rmse": est.metrics_["estimation"]["rmse"], "invariants": est.model_.invariants(),
           "dead_time_samples": est.model_.dead_time_samples}
else:
    ident = runner.identify(load_config())
    out = {"records": {k: v["model_rms_nm"] for k, v in ident.summary["records"].items()}}
out["s"] = time.perf_counter() - t0
out["cpu"] = time.process_time() - c0
print("RESULT " + json.dumps(out))
"""


def _run_timer(src, rec, what):
    # one core for each side: numba and the BLAS (numpy's lstsq/SVD) single-threaded; on a shared machine a
    # multi-threaded BLAS spends its time waiting for its threads (the fit: 30 s wall, 5.7 s CPU with it,
    # 1.6 s CPU without, same result)
    env = dict(os.environ, PYTHONPATH=str(src), NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", _TIMER, str(rec), what], env=env, capture_output=True, text=True,
                       check=False)
    for line in r.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise SystemExit(f"timer failed ({src}):\n{r.stderr[-2000:]}")


def speed(anchor: str = ANCHOR, repeats: int = 3):
    from piezostage.experiments.config import load_config
    from piezostage.experiments.runner import _record

    cfg = load_config()
    ic = cfg.identification
    with tempfile.TemporaryDirectory(prefix="bench-ident-") as tmp:
        tmp = __import__("pathlib").Path(tmp)
        # the study's design record, made once by this tree (both sides fit the same samples)
        i = ic.excitations.index(ic.design_record)
        t, u, y, x = _record(cfg.stage(), ic.design_record, ic.duration, cfg.fs, cfg.substeps, (ic.seed + i) % 2**31)
        rec = tmp / "record.npz"
        np.savez(rec, u=u, y=y, fs=cfg.fs, seed=ic.seed)
        arch = subprocess.run(["git", "-C", str(REPO), "archive", anchor, "src"], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=arch.stdout, check=True)
        sides = {"anchor": tmp / "src", "this tree": REPO / "src"}
        print(f"### Identification speed: hfm fit of the study's {ic.design_record} record ({u.size} samples, "
              f"{ic.duration:g} s at {cfg.fs:g} Hz, full twin), anchor {anchor[:10]}\n")
        for what in ("fit", "phase"):
            for src in sides.values():  # warm-up: numba compiles (anchor) or loads its cache
                _run_timer(src, rec, "fit")
            res = {k: [] for k in sides}
            for _ in range(repeats):
                for k, src in sides.items():
                    res[k].append(_run_timer(src, rec, what))
            # CPU time of the process (single-threaded numba): what the work costs on a loaded machine,
            # where the wall time also counts the other processes' turns
            best = {k: min(v, key=lambda r: r["cpu"]) for k, v in res.items()}
            ratio = best["anchor"]["cpu"] / best["this tree"]["cpu"]
            if what == "fit":
                rows = [[k, f"{b['cpu']:.2f}", f"{b['s']:.2f}", ", ".join(f"{r['cpu']:.2f}" for r in res[k]),
                         f"{b['rmse'] * 1e9:.4f}", f"{b['dead_time_samples']:.3f}"] for k, b in best.items()]
                table(["code", "fit CPU time [s] (best)", "its wall time [s]", "all runs, CPU [s]", "fit RMSE [nm]",
                       "dead time [samples]"], rows)
                print(f"fit: anchor / this tree = **{ratio:.2f}x** faster in CPU time (target: <= 4 s)\n")
                inv_a, inv_b = best["anchor"]["invariants"], best["this tree"]["invariants"]
                table(["invariant", "anchor", "this tree", "relative difference"],
                      [[k, f"{inv_a[k]:.6g}", f"{inv_b[k]:.6g}", f"{inv_b[k] / inv_a[k] - 1:+.2e}"] for k in inv_a])
            else:
                rows = [[k, f"{b['cpu']:.2f}", f"{b['s']:.2f}", ", ".join(f"{r['cpu']:.2f}" for r in res[k])]
                        + [f"{v:.3f}" for v in b["records"].values()] for k, b in best.items()]
                table(["code", "identification phase CPU [s] (best)", "its wall time [s]", "all runs, CPU [s]"]
                      + [f"model RMS on {n} [nm]" for n in best["anchor"]["records"]], rows)
                print(f"phase: anchor / this tree = **{ratio:.2f}x** faster in CPU time (target: <= 5 s)\n")


# ------------------------------------------------------------------------------------------------
def twin():
    fs = 20_000.0
    broadband = multisine(f_min=5.0, f_max=2000.0, rms=0.6, period=0.1, offset=3.0, seed=5)
    broadband.name = "multisine 5-2000 Hz"
    cases = [("paper-sine", ps.paper_sine(), 0.4), ("paper-multi", ps.paper_multi(), 0.5), (broadband.name, broadband, 0.3)]
    st = ps.digital_twin(ideal=True)
    true = st.true_params("x").invariants()
    print("### Digital twin (ideal plant, fs = 20 kHz, 10 RK4 substeps): noise-free recovery\n")
    rows = []
    errs = {}
    for name, sig, dur in cases:
        res = ps.simulate(st, excitation=sig, duration=dur, fs=fs)
        t0 = time.perf_counter()
        est = HFMEstimator(dynamics="full").fit(res.u[:, 0], res.y[:, 0], dt=1 / fs)
        dt_fit = time.perf_counter() - t0
        inv = est.model_.invariants()
        errs[name] = {k: inv[k] / v - 1 for k, v in true.items()}
        rows.append([name, f"{dur:g} s", f"{dt_fit:.1f}", f"{est.metrics_['estimation']['rmse']:.2e}",
                     f"{max(abs(e) for e in errs[name].values()) * 100:.3g} %"])
    table(["excitation", "record", "fit time [s]", "RMSE [m]", "largest invariant error"], rows)
    table(["invariant", "true"] + [n for n, _, _ in cases],
          [[k, f"{v:.6g}"] + [f"{errs[n][k] * 100:+.2e} %" for n, _, _ in cases] for k, v in true.items()])
    print("### Digital twin with 2 nm sensor noise: free-run prediction of a fresh input\n")
    noise = 2e-9
    stn = ps.digital_twin(ideal=True, noise_rms=noise)
    rows = []
    for name, sig, dur in cases:
        res = ps.simulate(stn, excitation=sig, duration=dur, fs=fs, seed=1)
        est = HFMEstimator(dynamics="full").fit(res.u[:, 0], res.y[:, 0], dt=1 / fs)
        for vname, vsig in (("paper-sine", ps.paper_sine()), ("paper-multi", ps.paper_multi()),
                            ("sine 40 Hz 0-4 V", ps.Sines(2.0, [-2.0], [40.0], [math.pi / 2]))):
            if vname == name:
                continue
            rv = ps.simulate(stn, excitation=vsig, duration=0.25, fs=fs, seed=99)
            yp = est.predict(rv.u[:, 0], dt=1 / fs)
            e_meas = rms(yp - rv.y[:, 0])
            e_true = rms(yp - rv.x[:, 0])
            rows.append([name, vname, f"{est.noise_rms_ * 1e9:.2f}", f"{e_meas * 1e9:.2f}", f"{e_true * 1e9:.2f}",
                         "yes" if e_meas <= 3 * noise else "NO"])
    table(["trained on", "validated on (fresh noise)", "noise est. [nm]", "RMSE vs measured [nm]",
           "RMSE vs noise-free [nm]", "<= 3x noise (6 nm)"], rows)


# ------------------------------------------------------------------------------------------------
def _bw_steady(sig_seed, n_per, periods, fs, noise=0.0, rng=None):
    sig = multisine(f_min=5.0, f_max=150.0, rms=50.0, period=n_per / fs, seed=sig_seed)
    u = np.tile(sig(np.arange(n_per) / fs), periods + 2)
    y = simulate_oscillator(BoucWenOscillatorParams(), u, fs, periodic=True)
    u, y = u[2 * n_per:], y[2 * n_per:]
    if noise:
        y = y + noise * rng.standard_normal(y.size)
    return u, y


def bwsys():
    fs = 750.0
    t = BoucWenOscillatorParams()
    true = {"m_L": t.m_L, "c_L": t.c_L, "k_L": t.k_L, "alpha": t.alpha, "beta*gamma": t.beta * t.gamma,
            "beta*delta": t.beta * t.delta}
    print("### Simulated Bouc-Wen system (benchmark parameters, force input, 4096-sample multisine x 3)\n")
    rows = []
    rng = np.random.default_rng(0)
    for noise in (0.0, 2e-9):
        u, y = _bw_steady(1, 4096, 3, fs, noise, rng)
        t0 = time.perf_counter()
        est = BoucWenEstimator(input_unit="N").fit(u, y, dt=1 / fs)
        tf = time.perf_counter() - t0
        p = est.params_
        got = {"m_L": p.m_L, "c_L": p.c_L, "k_L": p.k_L, "alpha": p.alpha, "beta*gamma": p.gamma, "beta*delta": p.delta}
        uv, yv = _bw_steady(2, 4096, 2, fs, noise, rng)
        mv, _ = evaluate_model(est.model_, uv, yv, dt=1 / fs)
        rows.append([f"{noise * 1e9:g} nm", f"{tf:.1f}"] + [f"{(got[k] / v - 1) * 100:+.1e} %" for k, v in true.items()]
                    + [f"{mv['rmse'] * 1e9:.2f}", "yes" if noise == 0 or mv["rmse"] <= 3 * noise else "NO"])
    table(["noise", "fit [s]"] + list(true) + ["fresh-input RMSE [nm]", "<= 3x noise"], rows)


def bw():
    fs = 750.0
    truep = BoucWenOscillatorParams()
    # own validation signals with the true parameters (helper-1's simulator, not the fitting kernel)
    sig = multisine(f_min=5.0, f_max=150.0, rms=50.0, period=8192 / fs, seed=2024)
    u_ms = np.tile(sig(np.arange(8192) / fs), 2)
    y_ms = simulate_oscillator(truep, u_ms, fs, periodic=True)[8192:]
    n_sw = 153_000
    chirp = Chirp(amplitude=40.0, f0=18.0, f1=18.0 + n_sw / fs / 6.0, duration=n_sw / fs)
    u_sw = chirp(np.arange(n_sw) / fs)
    y_sw = simulate_oscillator(truep, u_sw, fs)
    print("### Bouc-Wen benchmark training records (force in N, 750 Hz, 40960 samples, fit on the full record)\n")
    print(f"own multisine: 8192 samples steady state, RMS {np.std(u_ms[8192:]):.2f} N, y RMS {np.std(y_ms):.3e} m; "
          f"own sweep: {n_sw} samples from rest, 40 N, 18 -> {18 + n_sw / fs / 6:.1f} Hz, y RMS {np.std(y_sw):.3e} m\n")
    rows = []
    for name in ("forgione", "ehh"):
        d = np.load(DATA / "boucwen" / f"boucwen_train_{name}.npz")
        u, y = d["u"], d["y"]
        t0 = time.perf_counter()
        est = BoucWenEstimator(input_unit="N").fit(u, y, dt=1 / fs)
        tf = time.perf_counter() - t0
        mdl = est.model_
        p = est.params_
        # (a) the fitted parameters in the same simulator as the truth: model error only
        yms_a = simulate_oscillator(p, u_ms, fs, periodic=True)[8192:]
        ysw_a = simulate_oscillator(p, u_sw, fs)
        # (b) the identified model's own free-run simulation (windowed-sinc / FFT interpolation)
        yms_b = mdl.simulate(u_ms, periodic=True)[8192:] - mdl.offset
        ysw_b = mdl.simulate(u_sw) - mdl.offset
        rows.append([name, f"{tf:.1f}", f"{est.metrics_['estimation']['rmse']:.3e}", f"{est.noise_rms_:.3e}",
                     f"{rms(yms_a - y_ms):.2e}", f"{rms(ysw_a - y_sw):.2e}", f"{rms(yms_b - y_ms):.2e}",
                     f"{rms(ysw_b - y_sw):.2e}",
                     f"m={p.m_L:.4f} c={p.c_L:.3f} k={p.k_L:.1f} a={p.alpha:.1f} bg={p.gamma:.2f} bd={p.delta:.2f}"])
    table(["training record", "fit time [s]", "fit RMSE [m]", "noise est. [m]", "multisine RMSE [m] (a)",
           "sweep RMSE [m] (a)", "multisine RMSE [m] (b)", "sweep RMSE [m] (b)", "parameters (beta = 1)"], rows)
    print("(a) fitted parameters simulated by the same simulator that made the truth; (b) IdentifiedModel.simulate "
          "(its own input interpolation). Targets: <= 5e-6 m on both; fit time <= 120 s.\n")


def sweep():
    """a sweep made as the benchmark's recipe says: the input known only at 750 Hz, interpolated
    band-limited (zero-padded FFT: at rest before and after) onto the integrator's grid, 20x
    upsampled integration (RK4 at 15 kHz, half-step input grid), output low-passed and decimated
    with 30th-order FIR filters in steps 2-2-5, from rest; predicted from its 750 Hz input alone by
    the model fitted on each training record, with this tree's windowed sinc and with the one before
    (Kaiser beta 8, +-10 samples: the anchor)"""
    U = sys.modules["piezostage.identification.upsample"]  # the module (the package exports a function of its name)

    fs = 750.0
    truep = BoucWenOscillatorParams()
    n_sw = 153_000
    chirp = Chirp(amplitude=40.0, f0=18.0, f1=18.0 + n_sw / fs / 6.0, duration=n_sw / fs)
    u_sw = chirp(np.arange(n_sw) / fs)
    y_rec = _recipe_sweep(truep, u_sw, fs)
    uh = _recipe_input(u_sw, 40)
    print(f"### Bouc-Wen sine sweep made by the benchmark's recipe ({n_sw} samples at 750 Hz, 40 N, 18 -> "
          f"{18 + n_sw / fs / 6:.1f} Hz, from rest)\n")
    new_filter = U._sinc_filter
    rows, acc = [], {}
    for name in ("forgione", "ehh"):
        d = np.load(DATA / "boucwen" / f"boucwen_train_{name}.npz")
        mdl = BoucWenEstimator(input_unit="N").fit(d["u"], d["y"], dt=1 / fs).model_
        row = [name]
        for label, filt in (("anchor", lambda f: ("kaiser", 8.0)), ("this tree", new_filter)):
            U._sinc_filter = filt
            try:
                e = mdl.simulate(u_sw) - mdl.offset - y_rec
                if name == "forgione":
                    ei = U.upsample(u_sw, 40, method="sinc") - uh
                    acc[label] = rms(ei[40 * 200: -40 * 200]) / rms(uh)
            finally:
                U._sinc_filter = new_filter
            row += [f"{rms(e):.2e}", f"{rms(e[: int(10 * fs)]):.2e}"]
        row.append("yes" if float(row[-2]) <= 1e-6 else "NO")
        rows.append(row)
    table(["training record", "RMSE [m] anchor interpolation", "first 10 s [m]", "RMSE [m] this tree",
           "first 10 s [m]", "<= 1e-6 m"], rows)
    print(f"input interpolation vs the recipe's band-limited input on the 15 kHz half-step grid (relative RMS, "
          f"200 samples from the ends): anchor {acc['anchor']:.1e}, this tree {acc['this tree']:.1e}\n")


def _recipe_input(u, f):
    """``u`` interpolated band-limited ``f`` times finer (zero-padded FFT, at rest before and after)"""
    n = u.size
    x = np.concatenate((u, np.zeros(4096)))  # at rest after the record too: no wrap-around
    X = np.fft.rfft(x)
    Y = np.zeros(x.size * f // 2 + 1, dtype=complex)
    Y[: X.size] = X
    if x.size % 2 == 0:
        Y[x.size // 2] *= 0.5
    return np.fft.irfft(Y, x.size * f)[: (n - 1) * f + 1] * f


def _recipe_sweep(p, u, fs, up=20):
    """the Bouc-Wen benchmark's data synthesis for a record ``u`` known at ``fs``: band-limited
    interpolation onto the half-step grid of an RK4 integration at ``up`` x fs, from rest, then the
    output decimated by 2, 2 and 5 with 30th-order FIR filters (scipy ``decimate``, zero phase)"""
    from scipy.signal import decimate

    from piezostage.models.hysteresis._kernels import bw_oscillator

    n = u.size
    uh = _recipe_input(u, 2 * up)
    out = np.empty((up * (n - 1) + 1, 3))
    bw_oscillator(p.pack(), uh, 1.0 / (up * fs), 1, np.zeros(3), out)
    yf = np.concatenate((out[:, 0], np.zeros(up - 1)))
    for q in (2, 2, 5):
        yf = decimate(yf, q, n=30, ftype="fir")
    return yf[:n]


# ------------------------------------------------------------------------------------------------
#: the rows of the measured-record tables besides the plain families: creep variants and --family auto
CREEP_ROWS = (("hfm", {"creep": 3, "creep_drive": "displacement"}), ("hfm", {"creep": "log", "creep_drive": "input"}))


def _fit_any(fam, opts, u, y, fs):
    if fam == "auto":
        return select_model(u, y, dt=1 / fs, **opts)
    return estimator(fam, **opts).fit(u, y, dt=1 / fs)


def _families(u, y, fs, splits, label, *, auto=True, creep=True):
    from piezostage.identification.analysis import classify_start, detect_period
    from piezostage.identification.select import candidate_label

    # the recorder's start-up transient (as a model without creep detects it) is not scored, for every row
    startup = classify_start(u, y, detect_period(u))[1]
    rows, selections = [], []
    todo = [(f, {}) for f in FAMILIES] + (list(CREEP_ROWS) if creep else []) + ([("auto", {})] if auto else [])
    for fam, opts in todo:
        t0 = time.perf_counter()
        est = _fit_any(fam, opts, u, y, fs)
        tf = time.perf_counter() - t0
        m = est.metrics_["estimation"]
        name = "auto -> " + est.model_.provenance["selection"]["selected"] if fam == "auto" else candidate_label(fam, opts)
        row = [name, est.dynamics_, f"{tf:.1f}", f"{est.dead_time_ * fs:.2f}", f"{m['rmse'] * 1e6:.4f}", f"{m['nrmse']:.4f}"]
        for a, b, c, d in splits:
            # fit on [a, b), then simulate the WHOLE record as in fitting (periodic steady state or from
            # rest) and score only the held-out samples [c, d)
            e2 = _fit_any(fam, opts, u[a:b], y[a:b], fs)
            _, yp = evaluate_model(e2.model_, u, y, dt=1 / fs)
            mv = fit_metrics(y[max(c, startup):d], yp[max(c, startup):d])
            row += [f"{mv['rmse'] * 1e6:.4f}", f"{mv['nrmse']:.4f}"]
            if fam == "auto":
                row[-2] = f"**{row[-2]}** ({e2.model_.provenance['selection']['selected']})"
                selections.append((label(a, b), e2.selection_))
        rows.append(row)
    head = ["model", "dynamics", "fit [s]", "dead time [samples]", "RMSE [um]", "NRMSE"]
    for a, b, c, d in splits:
        head += [f"val. RMSE [um] ({label(a, b)} -> {label(c, d)})", "val. NRMSE"]
    table(head, rows)
    for lab, sel in selections:
        print(f"--family auto fitted on {lab}: every candidate's validation error (fit on the first 70 %, the "
              "rest held out)\n")
        table(["candidate", "val. RMSE [um]", "val. NRMSE", "fit [s]", "selected"],
              [[r["label"], f"{r['validation_rmse'] * 1e6:.4f}" if "validation_rmse" in r else r["error"],
                f"{r.get('validation_nrmse', float('nan')):.4f}", f"{r['fit_s']:.1f}", "yes" if r["selected"] else ""]
               for r in sel])


def p885():
    d = np.load(DATA / "piezo" / "p885-dbo" / "p885_identification_1Hz.npz")
    u, y, fs = d["u_V"], d["y_um"] * 1e-6, float(d["fs"])
    print("### Measured P-885.91 identification record (200 Hz, 1 Hz sine 0-3.6 V, 8027 samples)\n")
    print("NRMSE = RMSE / std(y). Validation: fit on one half, free-run simulation of the whole record (periodic "
          "steady state, as in fitting), scored on the other half only; the held-out tracking record is never used.\n")
    _families(u, y, fs, [(0, 4000, 4000, 8027), (4000, 8027, 0, 4000)], lambda a, b: f"cycles {a // 200}-{b // 200}")


def v150():
    d = np.load(DATA / "piezo" / "tue-sparse-hysteresis" / "piezo_150V_1Hz.npz")
    u, y, fs = d["voltage_V"], d["displacement_um"] * 1e-6, float(d["fs"])
    print("### Measured 150 V, 1 Hz record (5 kHz, 50001 samples; rest until 3.257 s)\n")
    print("Validation: fit on 0-7 s, free-run simulation of the whole record from rest, scored on 7-10 s only.\n")
    _families(u, y, fs, [(0, 35000, 35000, 50001)], lambda a, b: f"{a / fs:g}-{b / fs:g} s", auto=False, creep=False)


def rate():
    from piezostage.identification import PrandtlIshlinskiiEstimator
    from piezostage.testing import rate_kit_record

    train = ((1, 2), (20, 20))
    opts = dict(n_operators=8, max_dead_time=5 / 5000.0)
    print("### Rate-dependent Prandtl-Ishlinskii (simulated actuator, 5 kHz; fitted on 1 Hz x 2 + 20 Hz x 20 "
          "periods, one record from rest)\n")
    for label, kw in (("rate-dependent actuator (radii x (1 + |du/dt| / 2000 V/s), 0.1 ms lag)", {}),
                      ("rate-dependent actuator without the lag", {"lag_s": 0.0}),
                      ("rate-independent actuator (fixed radii, no lag)", {"rate_dependent": False, "lag_s": 0.0})):
        u, y, dt = rate_kit_record(train, **kw)
        rows = []
        for rd in (False, True):
            t0 = time.process_time()
            est = PrandtlIshlinskiiEstimator(rate_dependent=rd, **opts).fit(u, y, dt=dt)
            cpu = time.process_time() - t0
            grow = est.model_.provenance.get("rate_dependence", {}).get("radius_growth_at_largest_rate", 0.0)
            errs = [evaluate_model(est.model_, *rate_kit_record(((f, 10),), seed=f, **kw)[:2], dt=dt)[0]["rmse"]
                    for f in (1, 20, 50, 100)]
            rows.append(["rate-dependent" if rd else "rate-independent", f"{100 * grow:.2f} %", f"{cpu:.1f}",
                         f"{est.metrics_['estimation']['rmse'] * 1e9:.2f}"] + [f"{e * 1e9:.2f}" for e in errs])
        print(f"{label}:\n")
        table(["model", "radius growth at 20 Hz", "fit CPU [s]", "fit RMSE [nm]", "1 Hz [nm]", "20 Hz [nm]",
               "50 Hz (unseen) [nm]", "100 Hz (unseen) [nm]"], rows)
        if kw.get("rate_dependent") is False:
            sel = select_model(u, y, dt=dt, candidates=[("linear", {}), ("prandtl-ishlinskii", opts),
                                                        ("prandtl-ishlinskii", {**opts, "rate_dependent": True})])
            print("select_model (held-out last 30 %): " + ", ".join(
                f"{'*' if r['selected'] else ''}{r['label']} {r['validation_rmse'] * 1e9:.3f} nm"
                for r in sel.selection_) + "\n")


SECTIONS = {"speed": speed, "twin": twin, "bwsys": bwsys, "bw": bw, "sweep": sweep, "p885": p885, "v150": v150, "rate": rate}

if __name__ == "__main__":
    args = sys.argv[1:]
    anchor = ANCHOR
    if "--anchor" in args:
        i = args.index("--anchor")
        anchor = args[i + 1]
        del args[i:i + 2]
    names = args or list(SECTIONS)
    for n in names:
        if n not in SECTIONS:
            raise SystemExit(f"unknown section {n!r}; choose from {', '.join(SECTIONS)}")
    t_all = time.perf_counter()
    for n in names:
        SECTIONS[n](anchor) if n == "speed" else SECTIONS[n]()
    print(f"total {time.perf_counter() - t_all:.0f} s")
