"""Why does the AISMC as written (METHOD §3.8 rule design, tau_p = tau_v = 0, no stiffness estimate)
settle in about 11-14 ms in the transient test when METHOD §6.6's prototype reports 4.6 ms?

Runs the transient test of METHOD §6.1 (stage at rest at 0, x_d = 20 um + 10 um sin(2 pi 10 t),
settling = the last time |x - x_d| >= 100 nm) at 20 kHz with the as-written design of the twin,
on the full twin, on the ideal plant, on the ideal plant plus one realism item, on the full twin
minus one item, and with single design changes; prints the settling times [ms] and the two terms
of the mechanism (the negative damping of the lagged stiffness cancellation against the LQR
damping).

    python benchmarks/bench_as_written.py
"""

from __future__ import annotations

import math

import numpy as np

import piezostage as ps
from piezostage.controllers.design import design_model

FS = 20000.0


def settle_ms(gains, stage, duration=0.04):
    res = ps.simulate(stage, controller=ps.AISMC(gains), reference=ps.transient_reference(), duration=duration, fs=FS)
    e = np.abs(res.x[:, 0] - res.r[:, 0])
    bad = np.flatnonzero(e >= 100e-9)
    sat = int(np.sum(res.monitors["saturated"][:, 0] != 0))
    return (bad[-1] + 1) / FS * 1e3 if bad.size else 0.0, e, sat


def main():
    twin = ps.digital_twin()
    full, ideal = twin.realism, twin.ideal().realism
    g = ps.design_aismc(twin, fs=FS, variant="as-written")
    tau = design_model(twin, FS).tau_loop
    print(f"as-written design: variant {g.variant}, f_n {g.f_n:.1f} Hz (rule w_n tau_loop = 0.35, tau_loop "
          f"{tau * 1e6:.0f} us), a {g.a:g} 1/s, p_o/2pi {g.p_o / 2 / math.pi:.0f} Hz, l0 {g.l0:.3f}, l1 {g.l1:g}, "
          f"K0/mu/K_max {g.K0:g}/{g.mu:g}/{g.K_max:g}, gamma {g.gamma:g}, tau_p {g.lag_compensation:g}, "
          f"tau_v {g.layer_lag:g}, k_adapt {g.k_adapt:g}")
    g400 = g.replace(f_n=400.0)
    s, e, sat = settle_ms(g, twin)
    print(f"full twin, rule f_n {g.f_n:.0f} Hz: settling {s:.2f} ms, |e| at 1/2/3/5 ms = "
          + "/".join(f"{e[int(m * FS / 1e3)] * 1e9:.0f}" for m in (1, 2, 3, 5)) + f" nm, saturated samples {sat}")
    for f_n in (300.0, 400.0, 500.0):
        print(f"full twin, f_n {f_n:.0f} Hz: settling {settle_ms(g.replace(f_n=f_n), twin)[0]:.2f} ms")
    print(f"ideal plant, f_n 400 Hz: settling {settle_ms(g400, twin.ideal())[0]:.2f} ms")
    items = {"one-sample delay": dict(delay_samples=full.delay_samples), "3 kHz amplifier": dict(amp_bandwidth=full.amp_bandwidth),
             "10 kHz sensor": dict(sensor_bandwidth=full.sensor_bandwidth), "mismatch §6.4": dict(mismatch=full.mismatch),
             "delay + amplifier + sensor": dict(delay_samples=full.delay_samples, amp_bandwidth=full.amp_bandwidth,
                                                sensor_bandwidth=full.sensor_bandwidth)}
    for name, kw in items.items():
        print(f"ideal + {name}, f_n 400 Hz: settling {settle_ms(g400, twin.replace(realism=ideal.replace(**kw)))[0]:.2f} ms")
    minus = {"amplifier lag": dict(amp_bandwidth=0.0), "sensor lag": dict(sensor_bandwidth=0.0),
             "second mode": dict(mode2_kappa=0.0), "noise": dict(noise_rms=0.0), "mismatch": dict(mismatch=None)}
    for name, kw in minus.items():
        print(f"full twin - {name}, f_n 400 Hz: settling {settle_ms(g400, twin.replace(realism=full.replace(**kw)))[0]:.2f} ms")
    changes = {"lag compensation tau_p = 0.7 tau_loop only": g400.replace(lag_compensation=0.7 * tau),
               "transient layer tau_v = tau_loop + 2/p_o only": g400.replace(layer_lag=tau + 2 / g.p_o),
               "l0 = 0": g400.replace(l0=0.0), "K0 = 200": g400.replace(K0=200.0)}
    for name, gg in changes.items():
        print(f"full twin, f_n 400 Hz, {name}: settling {settle_ms(gg, twin)[0]:.2f} ms")
    p = twin.nominal_params("x")
    w1 = math.sqrt(p.k / p.m)
    wn = 2 * math.pi * 400.0
    print(f"mechanism: Eq. (7) cancels k y/m with y lagged by tau_loop, a negative damping w1^2 tau_loop = "
          f"{w1 ** 2 * tau:.0f} 1/s against the LQR damping k2 = 2 zeta w_n = {2 * g.zeta * wn:.0f} 1/s at 400 Hz")


if __name__ == "__main__":
    main()
