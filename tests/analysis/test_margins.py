"""Loop margins: the grid procedure against python-control, and the margins of the linearised
loop against those measured on the twin by multisine injection."""

import math

import control as ct
import numpy as np
import pytest

import piezostage as ps
from piezostage.analysis import loop_analysis, loop_margins
from piezostage.deploy import measure_loop


def test_margins_of_a_known_loop():
    # integrator, 1 kHz resonance, 3 kHz lag, ZOH and a one-sample delay at 20 kHz
    Ts = 5e-5
    w = 2 * np.pi * 1000.0
    G = ct.c2d(ct.tf([3e2], [1, 0]) * ct.tf([w * w], [1, 2 * 0.03 * w, w * w]) * ct.tf([1], [1 / (2 * np.pi * 3e3), 1]),
               Ts, "zoh") * ct.tf([1], [1, 0], Ts)

    def Lz(x):
        return np.asarray(G(np.exp(2j * np.pi * np.asarray(x, dtype=float) * Ts))).ravel()

    f = np.geomspace(0.5, 9990.0, 20000)
    m = loop_margins(f, Lz(f), exact=Lz)
    # the refined crossings satisfy their defining conditions exactly
    assert abs(Lz(m.gain_crossover_hz)[0]) == pytest.approx(1.0, abs=1e-10)
    Lpc = Lz(m.phase_crossover_hz)[0]
    assert Lpc.real < 0 and abs(Lpc.imag) < 1e-10 * abs(Lpc)
    assert m.gain_margin_db == pytest.approx(-20 * math.log10(abs(Lpc)))
    assert m.phase_margin_deg == pytest.approx(180 + math.degrees(np.angle(Lz(m.gain_crossover_hz)[0])))
    # and agree with python-control (which falls back to its frequency-grid method here)
    with pytest.warns(UserWarning):
        gm, pm, sm, wpc, wgc, _ = ct.stability_margins(G)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(gm), abs=0.01)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.01)
    assert m.modulus_margin == pytest.approx(sm, rel=1e-3)
    assert m.phase_crossover_hz == pytest.approx(wpc / (2 * np.pi), rel=1e-4)
    # bandwidth: |T| = 1/sqrt(2) there
    Lb = Lz(m.bandwidth_hz)[0]
    assert abs(Lb / (1 + Lb)) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    # the same margins from a coarse grid alone (interpolated), as for a measurement
    fc = np.arange(5.0, 9000.0, 5.0)
    mg = loop_margins(fc, Lz(fc))
    assert mg.gain_margin_db == pytest.approx(m.gain_margin_db, abs=0.1)
    assert mg.phase_margin_deg == pytest.approx(m.phase_margin_deg, abs=0.5)


def test_pid_margins_linearised_and_measured_on_the_twin(twin):
    pid = ps.PID(ps.design_pid(twin))
    lin = loop_analysis(pid, twin, true=True)
    assert lin.stable and lin.controller.exact
    # the linearisation agrees with the B1 design's own margin calculation at k + beta0 sigma0
    meas = measure_loop(pid, twin, amplitude=5e-3, period=0.2, n_periods=5, seed=1)
    a, b = lin.margins, meas.margins
    assert abs(a.gain_margin_db - b.gain_margin_db) < 1.0
    assert abs(a.phase_margin_deg - b.phase_margin_deg) < 5.0
    assert b.phase_crossover_hz == pytest.approx(a.phase_crossover_hz, rel=0.02)
    assert b.gain_crossover_hz == pytest.approx(a.gain_crossover_hz, rel=0.05)
    assert b.peak_sensitivity == pytest.approx(a.peak_sensitivity, rel=0.05)


def test_aismc_margins_linearised_and_measured_on_the_twin(twin):
    ctl = ps.AISMC(ps.design_aismc(twin))
    lin = loop_analysis(ctl, twin, true=True)
    meas = measure_loop(ctl, twin, amplitude=5e-3, period=0.2, n_periods=5, seed=2)
    a, b = lin.margins, meas.margins
    assert lin.stable
    assert abs(a.gain_margin_db - b.gain_margin_db) < 1.0 and abs(a.phase_margin_deg - b.phase_margin_deg) < 5.0
    assert b.bandwidth_hz == pytest.approx(a.bandwidth_hz, rel=0.05)


def test_unstable_loop_is_reported(twin):
    g = ps.PIDGains(fs=20e3, kp=2e4, ki=1.5e7, kd=1.0, feedforward=twin.x)
    la = loop_analysis(ps.PID(g), twin)
    assert not la.stable and la.max_pole > 1.0
    assert la.margins.gain_margin_db < 0


def test_reference_injection_gives_the_loop_of_a_one_dof_controller(twin):
    # PID without feedforward: u = C (r - y), so T = Y/R and L = T/(1 - T) are the loop's
    pid = ps.PID(ps.PIDGains(fs=20e3, ki=ps.design_pid(twin, kd=0.0, notch=False).ki))
    lin = loop_analysis(pid, twin, true=True)
    meas = measure_loop(pid, twin, injection="reference", amplitude=200e-9, period=0.2, n_periods=4, seed=3)
    assert meas.injection == "reference"
    a, b = lin.margins, meas.margins
    assert abs(a.phase_margin_deg - b.phase_margin_deg) < 5.0 and abs(a.gain_margin_db - b.gain_margin_db) < 1.0
