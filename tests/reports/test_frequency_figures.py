"""Frequency-domain figures: written atomically, one per controller for a report section."""

import numpy as np

import piezostage as ps
from piezostage.analysis import FRF, Resonance
from piezostage.reports.frequency_figures import bode_figure, controller_loops


def test_bode_figure_with_model_coherence_and_resonances(tmp_path):
    f = np.geomspace(5, 5000, 400)
    s = 2j * np.pi * f
    w = 2 * np.pi * 1000
    H = w * w / (s * s + 0.06 * w * s + w * w)
    coh = np.where(f < 3000, 0.999, 0.2)
    r = Resonance(f_hz=1000.0, zeta=0.03, peak_hz=1000.0, peak_db=24.0, band_hz=(950.0, 1050.0), n_points=20, fit_error=0.0)
    p = bode_figure(f, H * (1 + 0.01j), tmp_path / "b.png", coherence=coh, model=(f, H), resonances=[r], unit="um/V")
    assert p.stat().st_size > 20_000 and not list(tmp_path.glob("*.tmp*"))
    frf = FRF(f=f, H=H, coherence=coh, method="exact", n_averages=1, resolution=1.0, fs=20e3)
    assert frf.columns()["mag_dB"].shape == f.shape


def test_controller_loops_for_a_report_section(tmp_path, twin):
    ctrls = {"pid": ps.PID(ps.design_pid(twin)), "smc": ps.SMC(ps.design_smc(twin))}
    out = controller_loops(ctrls, twin, tmp_path, measure=False)
    assert set(out) == {"pid", "smc"}
    for name, d in out.items():
        assert d["stable"] and d["measured"] is None and d["margins"]["gain_margin_db"] > 3.0
        assert d["bode"].name == f"loop_{name}_bode.png" and d["nyquist"].stat().st_size > 10_000
