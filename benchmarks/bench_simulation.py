"""Speed of the sampled-data simulator against its anchors, side by side in one run.

The same 1 s closed loop (one axis of the digital twin, PID + model feedforward at 10 kHz, 10 RK4
substeps per period, one-sample delay, saturation, 3 kHz amplifier and 10 kHz sensor lags, the
4.2 kHz second mode, true-vs-nominal mismatch; noise and quantisation off so that every
implementation computes the same trajectory) is run by

  1. piezostage.simulate                      (the fused compiled loop)
  2. python-control: a discrete nlsys interconnection of plant and PID, input_output_response
  3. scipy solve_ivp per control interval (RK45, max_step = T_s/10)
  4. a hand-fused numba loop of the same equations (scalar code, the anchor for "within 1.5x")

and then: the CLI (`piezostage simulate --format npz --no-figure`, in-process, 1 s and 10 s at 10 kHz,
open loop on the full twin: noise, ADC/DAC quantisation, delay, lags, second mode) against a hand-fused
loop of exactly that run (its output checked against the CLI's file), and the batched form against a hand-fused
structure-of-arrays batched loop (plant-seconds per wall-second). Every anchor's trajectory is
checked against piezostage's before its time is reported.

    python benchmarks/bench_simulation.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import tempfile
import time

import numba as nb
import numpy as np

import piezostage as ps
from piezostage.models import Stage, StageParams

FS = 10e3
SUB = 10
KI = 2.0e7
WF = 2 * math.pi * 3000.0


def best_of(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


# ---------------------------------------------------------------------------------------------
# plant and PID equations written out once more, independently of the package
# ---------------------------------------------------------------------------------------------
def coefficients(stage: Stage, nominal: StageParams):
    p = stage.true_params("x")
    r = stage.realism
    plant = np.array([p.m, p.c, p.k, p.g_u, p.psi[1], p.sigma0, p.sigma1, p.beta0, p.beta1,
                      2 * math.pi * r.amp_bandwidth, 2 * math.pi * r.sensor_bandwidth, 2 * math.pi * r.mode2_freq,
                      r.mode2_zeta, r.mode2_kappa, p.u_min, p.u_max])
    ff = np.array([nominal.m, nominal.c, nominal.k, nominal.psi[1], nominal.g_u])
    return plant, ff


def rhs_py(s, u, P):
    m, c, k, gu, p3, s0, s1, b0, b1, wa, ws, w2, z2, k2 = P[:14]
    x, v, z, q, qd, ua, ys = s
    F = gu * ua
    return np.array([
        v,
        (F - c * v - k * x - p3 * x**3 - b0 * z + b1 * s1 * abs(v) * z) / m,
        s0 * v - s1 * abs(v) * z,
        qd,
        k2 * w2 * w2 * F / k - 2 * z2 * w2 * qd - w2 * w2 * q,
        wa * (u - ua),
        ws * (x + q - ys),
    ])


def rk4_py(s, u, P, h, n):
    for _ in range(n):
        a = rhs_py(s, u, P)
        b = rhs_py(s + 0.5 * h * a, u, P)
        c = rhs_py(s + 0.5 * h * b, u, P)
        d = rhs_py(s + h * c, u, P)
        s = s + h / 6 * (a + 2 * b + 2 * c + d)
    return s


def pid_py(I, D, ep, sat, y, r, rd, rdd, FF, dt, first):
    e = r - y
    if first:
        ep = e
    if not ((sat > 0 and e > 0) or (sat < 0 and e < 0)):
        I = I + dt * e
    D = (D + WF * (e - ep)) / (1 + WF * dt)
    m, c, k, p3, gu = FF
    u = KI * I + (m * rdd + c * rd + k * r + p3 * r**3) / gu
    us = min(max(u, 0.0), 7.5)
    sat = 1.0 if u > 7.5 else (-1.0 if u < 0.0 else 0.0)
    return us, I, D, e, sat


@nb.njit(cache=True, fastmath=False)
def fused(P, FF, R, n, dt, sub):
    """hand-fused scalar loop: PID + ZOH + one-sample delay + RK4 plant"""
    m, c, k, gu, p3, s0, s1, b0, b1, wa, ws, w2, z2, k2, umin, umax = P
    fm, fc, fk, fp3, fgu = FF
    x = v = z = q = qd = ua = ys = 0.0
    I = D = ep = sat = 0.0
    held = 0.0
    h = dt / sub
    out = np.empty(n)
    for kk in range(n):
        y = ys
        out[kk] = x + q
        r = R[kk, 0]
        e = r - y
        if kk == 0:
            ep = e
        if not ((sat > 0 and e > 0) or (sat < 0 and e < 0)):
            I += dt * e
        D = (D + WF * (e - ep)) / (1 + WF * dt)
        ep = e
        u = KI * I + (fm * R[kk, 2] + fc * R[kk, 1] + fk * r + fp3 * r * r * r) / fgu
        us = min(max(u, umin), umax)
        sat = 1.0 if u > umax else (-1.0 if u < umin else 0.0)
        uin = held
        held = us
        for _ in range(sub):
            # stage 1
            F = gu * ua
            a1 = v
            a2 = (F - c * v - k * x - p3 * x * x * x - b0 * z + b1 * s1 * abs(v) * z) / m
            a3 = s0 * v - s1 * abs(v) * z
            a4 = qd
            a5 = k2 * w2 * w2 * F / k - 2 * z2 * w2 * qd - w2 * w2 * q
            a6 = wa * (uin - ua)
            a7 = ws * (x + q - ys)
            # stage 2
            X, V, Z, Q, QD, UA, YS = x + 0.5 * h * a1, v + 0.5 * h * a2, z + 0.5 * h * a3, q + 0.5 * h * a4, qd + 0.5 * h * a5, ua + 0.5 * h * a6, ys + 0.5 * h * a7
            F = gu * UA
            b1_ = V
            b2_ = (F - c * V - k * X - p3 * X * X * X - b0 * Z + b1 * s1 * abs(V) * Z) / m
            b3_ = s0 * V - s1 * abs(V) * Z
            b4_ = QD
            b5_ = k2 * w2 * w2 * F / k - 2 * z2 * w2 * QD - w2 * w2 * Q
            b6_ = wa * (uin - UA)
            b7_ = ws * (X + Q - YS)
            # stage 3
            X, V, Z, Q, QD, UA, YS = x + 0.5 * h * b1_, v + 0.5 * h * b2_, z + 0.5 * h * b3_, q + 0.5 * h * b4_, qd + 0.5 * h * b5_, ua + 0.5 * h * b6_, ys + 0.5 * h * b7_
            F = gu * UA
            c1_ = V
            c2_ = (F - c * V - k * X - p3 * X * X * X - b0 * Z + b1 * s1 * abs(V) * Z) / m
            c3_ = s0 * V - s1 * abs(V) * Z
            c4_ = QD
            c5_ = k2 * w2 * w2 * F / k - 2 * z2 * w2 * QD - w2 * w2 * Q
            c6_ = wa * (uin - UA)
            c7_ = ws * (X + Q - YS)
            # stage 4
            X, V, Z, Q, QD, UA, YS = x + h * c1_, v + h * c2_, z + h * c3_, q + h * c4_, qd + h * c5_, ua + h * c6_, ys + h * c7_
            F = gu * UA
            d1_ = V
            d2_ = (F - c * V - k * X - p3 * X * X * X - b0 * Z + b1 * s1 * abs(V) * Z) / m
            d3_ = s0 * V - s1 * abs(V) * Z
            d4_ = QD
            d5_ = k2 * w2 * w2 * F / k - 2 * z2 * w2 * QD - w2 * w2 * Q
            d6_ = wa * (uin - UA)
            d7_ = ws * (X + Q - YS)
            x += h / 6 * (a1 + 2 * b1_ + 2 * c1_ + d1_)
            v += h / 6 * (a2 + 2 * b2_ + 2 * c2_ + d2_)
            z += h / 6 * (a3 + 2 * b3_ + 2 * c3_ + d3_)
            q += h / 6 * (a4 + 2 * b4_ + 2 * c4_ + d4_)
            qd += h / 6 * (a5 + 2 * b5_ + 2 * c5_ + d5_)
            ua += h / 6 * (a6 + 2 * b6_ + 2 * c6_ + d6_)
            ys += h / 6 * (a7 + 2 * b7_ + 2 * c7_ + d7_)
    return out


@nb.njit(cache=True)
def _rhs_nb(P, x, v, z, q, qd, ua, ys, uin):
    m, c, k, gu, p3, s0, s1, b0, b1, wa, ws, w2, z2, k2 = P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12], P[13]
    F = gu * ua
    return (v, (F - c * v - k * x - p3 * x * x * x - b0 * z + b1 * s1 * abs(v) * z) / m, s0 * v - s1 * abs(v) * z,
            qd, k2 * w2 * w2 * F / k - 2 * z2 * w2 * qd - w2 * w2 * q, wa * (uin - ua), ws * (x + q - ys))


@nb.njit(cache=True)
def _quantize(v, lsb):
    return math.floor(v / lsb + 0.5) * lsb if lsb > 0.0 else v


@nb.njit(cache=True)
def fused_openloop_twin(P, U, noise, dac_lsb, adc_lsb, n, dt, sub):
    """hand-fused open-loop run of the full twin as the CLI simulates it: saturation and DAC
    quantisation of the commanded voltage, one-sample delay under zero-order hold, RK4 plant (with
    amplifier and sensor lags and the second mode), sensor noise and ADC quantisation of the output.
    Returns (true displacement, measured displacement, held voltage) per sample."""
    x = v = z = q = qd = ua = ys = 0.0
    h = dt / sub
    xo = np.empty(n)
    yo = np.empty(n)
    uo = np.empty(n)
    held = 0.0
    for kk in range(n):
        xo[kk] = x + q
        yo[kk] = _quantize(ys + noise[kk], adc_lsb)
        uin = held
        uo[kk] = uin
        held = _quantize(min(max(U[kk], P[14]), P[15]), dac_lsb)
        for _ in range(sub):
            a = _rhs_nb(P, x, v, z, q, qd, ua, ys, uin)
            b = _rhs_nb(P, x + 0.5 * h * a[0], v + 0.5 * h * a[1], z + 0.5 * h * a[2], q + 0.5 * h * a[3], qd + 0.5 * h * a[4], ua + 0.5 * h * a[5], ys + 0.5 * h * a[6], uin)
            c = _rhs_nb(P, x + 0.5 * h * b[0], v + 0.5 * h * b[1], z + 0.5 * h * b[2], q + 0.5 * h * b[3], qd + 0.5 * h * b[4], ua + 0.5 * h * b[5], ys + 0.5 * h * b[6], uin)
            d = _rhs_nb(P, x + h * c[0], v + h * c[1], z + h * c[2], q + h * c[3], qd + h * c[4], ua + h * c[5], ys + h * c[6], uin)
            x += h / 6 * (a[0] + 2 * b[0] + 2 * c[0] + d[0])
            v += h / 6 * (a[1] + 2 * b[1] + 2 * c[1] + d[1])
            z += h / 6 * (a[2] + 2 * b[2] + 2 * c[2] + d[2])
            q += h / 6 * (a[3] + 2 * b[3] + 2 * c[3] + d[3])
            qd += h / 6 * (a[4] + 2 * b[4] + 2 * c[4] + d[4])
            ua += h / 6 * (a[5] + 2 * b[5] + 2 * c[5] + d[5])
            ys += h / 6 * (a[6] + 2 * b[6] + 2 * c[6] + d[6])
    return xo, yo, uo


def twin_openloop_anchor(P, realism, n, seed=0):
    """the anchor's whole run, from the excitation Signal and the noise seed (what the CLI starts from)"""
    U = ps.paper_multi()(np.arange(n) / FS)
    noise = np.random.default_rng(seed).standard_normal(n) * realism.noise_rms
    return fused_openloop_twin(P, U, noise, realism.dac_range / 2.0 ** realism.dac_bits,
                               realism.adc_range / 2.0 ** realism.adc_bits, n, 1 / FS, SUB)


@nb.njit(cache=True, parallel=True)
def fused_batch(P, FF, R, n, dt, sub):
    """hand-fused structure-of-arrays batch: P (16, n_b); one thread per plant range"""
    n_b = P.shape[1]
    out = np.empty((n, n_b))
    for b in nb.prange(n_b):
        col = np.empty(16)
        for j in range(16):
            col[j] = P[j, b]
        out[:, b] = fused(col, FF, R, n, dt, sub)
    return out


# ---------------------------------------------------------------------------------------------
def run_piezostage(stage, ctrl, ref, duration):
    return ps.simulate(stage, controller=ctrl, reference=ref, duration=duration, fs=FS, substeps=SUB)


def run_python_control(P, FF, R, n):
    import control as ct

    dt = 1.0 / FS
    h = dt / SUB

    def plant_update(t, x, u, params):
        s = rk4_py(x[:7], x[7], P, h, SUB)          # integrate with the held (delayed) voltage
        return np.concatenate([s, [min(max(u[0], 0.0), 7.5)]])

    def plant_output(t, x, u, params):
        return np.array([x[6], x[0] + x[3]])        # sensor output, true displacement

    def pid_core(x, u):
        I, D, ep, sat, first = x
        us, I, D, e, sat = pid_py(I, D, ep, sat, u[0], u[1], u[2], u[3], FF, dt, first > 0.5)
        return us, np.array([I, D, e, sat, 0.0])

    def pid_update(t, x, u, params):
        return pid_core(x, u)[1]

    def pid_output(t, x, u, params):
        return np.array([pid_core(x, u)[0]])

    plant = ct.nlsys(plant_update, plant_output, inputs=["u"], outputs=["y", "xt"], states=8, dt=dt, name="plant")
    pid = ct.nlsys(pid_update, pid_output, inputs=["y", "r", "rd", "rdd"], outputs=["u"], states=5, dt=dt, name="pid")
    loop = ct.interconnect([plant, pid], connections=[["plant.u", "pid.u"], ["pid.y", "plant.y"]],
                           inplist=["pid.r", "pid.rd", "pid.rdd"], inputs=["r", "rd", "rdd"],
                           outlist=["plant.xt", "pid.u"], outputs=["xt", "u"], dt=dt)
    T = np.arange(n) * dt
    x0 = np.zeros(13)
    x0[8 + 4] = 1.0  # pid 'first sample' flag
    resp = ct.input_output_response(loop, T, R[:n].T, X0=x0)
    return resp.outputs[0]


def run_solve_ivp(P, FF, R, n):
    from scipy.integrate import solve_ivp

    dt = 1.0 / FS
    s = np.zeros(7)
    I = D = ep = sat = 0.0
    held = 0.0
    out = np.empty(n)

    def f(t, s, u):
        return rhs_py(s, u, P)

    for k in range(n):
        out[k] = s[0] + s[3]
        us, I, D, ep, sat = pid_py(I, D, ep, sat, s[6], R[k, 0], R[k, 1], R[k, 2], FF, dt, k == 0)
        sol = solve_ivp(f, (0.0, dt), s, args=(held,), max_step=dt / SUB)
        s = sol.y[:, -1]
        held = us
    return out


def closed_loop_case():
    """(stage, nominal X parameters, PID+FF controller, reference, steps, reference samples) of the 1 s
    closed loop at 10 kHz (the twin with noise, quantisation and X-Y coupling off)"""
    stage = ps.digital_twin(noise_rms=0.0, adc_bits=0, dac_bits=0, coupling_xy=0.0)
    nominal = stage.nominal_params("x")
    ctrl = ps.PID(ps.PIDGains(fs=FS, ki=KI, feedforward=nominal))
    ref = ps.sine_reference(10.0)
    n = int(FS * 1.0)
    return stage, nominal, ctrl, ref, n, ref.sample(n, 1 / FS)


def batched_comparison(n_batch, repeat=3):
    """plant-seconds per wall-second of ``simulate_batch`` and of the hand-fused SoA anchor ``fused_batch``
    (the 1 s PID+FF closed loop at 10 kHz on ``n_batch`` plants, m and k spread 5 %; warmed up, best of
    ``repeat`` each, interleaved), and the anchor's largest |dx| relative to the span of x"""
    stage, nominal, ctrl, ref, n, R = closed_loop_case()
    _, FF = coefficients(stage, nominal)
    rng = np.random.default_rng(0)
    base = stage.true_params("x")
    plants = [base.replace(m=base.m * (1 + 0.05 * rng.standard_normal()), k=base.k * (1 + 0.05 * rng.standard_normal()))
              for _ in range(n_batch)]
    realism = stage.realism.replace(mismatch=None)
    PB = np.stack([coefficients(Stage(x=p, realism=realism), nominal)[0] for p in plants], axis=1)
    ps.simulate_batch(plants[:2], ctrl, reference=ref, duration=0.01, fs=FS, substeps=SUB, realism=realism)
    fused_batch(PB[:, :2].copy(), FF, R, 10, 1 / FS, SUB)
    t_b, t_fb = math.inf, math.inf
    for _ in range(repeat):
        t, bres = best_of(lambda: ps.simulate_batch(plants, ctrl, reference=ref, duration=1.0, fs=FS, substeps=SUB,
                                                    realism=realism, chunk=max(1, n_batch // (2 * nb.get_num_threads()))), 1)
        t_b = min(t_b, t)
        t, xfb = best_of(lambda: fused_batch(PB, FF, ref.sample(n, 1 / FS), n, 1 / FS, SUB), 1)
        t_fb = min(t_fb, t)
    err = np.max(np.abs(xfb - bres.x)) / np.ptp(bres.x)
    return n_batch / t_b, n_batch / t_fb, err


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter anchor runs for python-control and solve_ivp (scaled)")
    ap.add_argument("--batch", type=int, default=64, help="plants in the batched comparison")
    ap.add_argument("--cli-repeat", type=int, default=15, help="interleaved repeats of the CLI and its anchor (1 s run)")
    args = ap.parse_args()

    stage, nominal, ctrl, ref, n, R = closed_loop_case()
    P, FF = coefficients(stage, nominal)

    # warm up the compiled code (compile time is not what is measured)
    run_piezostage(stage, ctrl, ref, 0.01)
    fused(P, FF, R, 10, 1 / FS, SUB)

    t_ps, res = best_of(lambda: run_piezostage(stage, ctrl, ref, 1.0), 7)
    # the anchor, like piezostage, starts from the reference Signal object
    t_fu, x_fu = best_of(lambda: fused(P, FF, ref.sample(n, 1 / FS), n, 1 / FS, SUB), 7)
    err_fu = np.max(np.abs(x_fu - res.x[:, 0]))

    n_anchor = n // 10 if args.quick else n
    t_ct, x_ct = best_of(lambda: run_python_control(P, FF, R, n_anchor), 1)
    t_iv, x_iv = best_of(lambda: run_solve_ivp(P, FF, R, n_anchor), 1)
    scale = n / n_anchor
    t_ct *= scale
    t_iv *= scale
    err_ct = np.max(np.abs(x_ct - res.x[:n_anchor, 0]))
    err_iv = np.max(np.abs(x_iv - res.x[:n_anchor, 0]))

    # CLI, in-process, open loop 1 s at 10 kHz of the full twin (noise, quantisation, delay, lags,
    # second mode), npz and no figure; anchor: the hand-fused loop of exactly that run, checked
    # against the CLI's file before its time counts
    from piezostage.cli import main as cli

    twin = ps.digital_twin()
    Ptw, _ = coefficients(twin, nominal)
    twin_openloop_anchor(Ptw, twin.realism, 10)

    def cli_vs_anchor(seconds, repeat):
        n_run = int(FS * seconds)
        with tempfile.TemporaryDirectory() as tmp:
            argv = ["simulate", "--excitation", "paper-multi", "--duration", str(seconds), "--fs", str(FS),
                    "--substeps", str(SUB), "--format", "npz", "--no-figure", "--quiet", "--out", tmp]
            if cli(argv) != 0:
                raise SystemExit("the CLI run failed")
            with np.load(os.path.join(tmp, "simulation.npz")) as f:
                got = {k: f[k] for k in f.files}
            t_c, t_a = [], []
            for _ in range(repeat):   # interleaved, so that a busy moment hits both
                t_c.append(best_of(lambda: cli(argv), 1)[0])
                t_a.append(best_of(lambda: twin_openloop_anchor(Ptw, twin.realism, n_run), 1)[0])
        xa, ya, ua_ = twin_openloop_anchor(Ptw, twin.realism, n_run)
        span = np.ptp(xa)
        dev = {"x": np.max(np.abs(got["x_um"] * 1e-6 - xa)) / span, "y": np.max(np.abs(got["y_um"] * 1e-6 - ya)) / span,
               "u": np.max(np.abs(got["u_V"] - ua_)) / np.ptp(ua_)}
        # an anchor that computes something else measures nothing: x to round-off, y and u to one LSB
        r = twin.realism
        if dev["x"] > 1e-12 or dev["y"] * span > r.adc_range / 2 ** r.adc_bits or dev["u"] * np.ptp(ua_) > r.dac_range / 2 ** r.dac_bits:
            raise SystemExit(f"the hand-fused anchor disagrees with the CLI's file: {dev}")
        return min(t_c), min(t_a), dev, got["t_s"].shape[0]

    thr_ps, thr_fb, err_b = batched_comparison(args.batch)

    span = np.ptp(res.x[:, 0])
    print(f"bench_simulation  {time.strftime('%Y-%m-%d %H:%M')}  {platform.node()}  {platform.processor() or platform.machine()}  "
          f"numba threads {nb.get_num_threads()}")
    print("1 s closed loop, PID+FF at 10 kHz, 10 RK4 substeps (times: best of repeats; anchors scaled to 1 s when --quick)")
    print(f"{'implementation':44s} {'time [s]':>10s} {'ratio vs piezostage':>20s} {'max |dx| vs piezostage':>24s}")
    print(f"{'piezostage.simulate':44s} {t_ps:10.4f} {1.0:20.2f} {'-':>24s}")
    print(f"{'hand-fused numba loop':44s} {t_fu:10.4f} {t_fu / t_ps:20.2f} {err_fu / span:21.1e} rel")
    print(f"{'python-control nlsys + input_output_response':44s} {t_ct:10.3f} {t_ct / t_ps:20.0f} {err_ct / span:21.1e} rel")
    print(f"{'solve_ivp per control interval':44s} {t_iv:10.3f} {t_iv / t_ps:20.0f} {err_iv / span:21.1e} rel")
    print()
    print(f"piezostage vs hand-fused: {t_ps / t_fu:.2f}x the hand-fused time (target <= 1.5)")
    print(f"python-control / piezostage: {t_ct / t_ps:.0f}x (target >= 200)")
    print()
    print("CLI in-process, `simulate --excitation paper-multi --format npz --no-figure` (full twin, open loop, 10 kHz, "
          f"{SUB} substeps) vs the hand-fused loop of the same run (interleaved, best of {args.cli_repeat})")
    t_api, _ = best_of(lambda: ps.simulate(twin, excitation=ps.paper_multi(), duration=1.0, fs=FS, substeps=SUB), 7)
    for seconds in (1, 10):
        t_c, t_a, dev, rows = cli_vs_anchor(seconds, args.cli_repeat if seconds == 1 else max(3, args.cli_repeat // 3))
        extra = f"; API simulate / hand-fused = {t_api / t_a:.2f}" if seconds == 1 else ""
        print(f"  {seconds:2d} s ({rows} rows): CLI {t_c * 1e3:.2f} ms, hand-fused {t_a * 1e3:.2f} ms, CLI / hand-fused = "
              f"{t_c / t_a:.2f} (target <= 1.5){extra}; file vs anchor: max |dx| {dev['x']:.1e}, |dy| {dev['y']:.1e} "
              f"of the span, |du| {dev['u']:.1e} of the voltage span")
    print()
    print(f"batched, {args.batch} plants x 1 s: piezostage {thr_ps:.1f} plant-s/s, hand-fused SoA {thr_fb:.1f} plant-s/s, "
          f"ratio {thr_ps / thr_fb:.2f} (target >= 0.6); max |dx| {err_b:.1e} rel")


if __name__ == "__main__":
    main()
