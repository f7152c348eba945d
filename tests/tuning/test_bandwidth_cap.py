"""tuning.aismc: the auto-design's bandwidth for an identified model stays at or below the rules' resonance
bound 0.5 f_1, however far past it the design stage stays stable (a model whose resonance is well damped;
benchmarks/RESULTS.md, the unseen stage on a second machine); a Stage is designed as before."""

import math

import piezostage as ps
from piezostage.controllers.design import F1_FRACTION
from piezostage.identification import IdentifiedModel
from piezostage.controllers import design

FS = 20e3


def _overdamped(twin):
    """the twin's X axis with twice the moving mass and twenty times its damping (modal zeta 0.31, f_1 681 Hz),
    as an identified model with the twin's I/O lag and noise, and as a Stage (uncapped: 387 Hz)"""
    p = twin.nominal_params("x")
    q = p.replace(b=p.b * 20, m=p.m * 2)
    model = IdentifiedModel(family="hfm", params=q, dynamics="full", dt=1.0 / FS,
                            dead_time=twin.realism.io_lag_s(FS) - 1.5 / FS, noise_rms=twin.realism.noise_rms)
    return model, twin.replace(x=q, y=q, z=q), math.sqrt(q.k / q.m) / (2 * math.pi)


def test_the_auto_bandwidth_of_an_identified_model_is_capped_at_half_the_first_resonance(twin, monkeypatch):
    model, stage, f1 = _overdamped(twin)
    g = ps.design_aismc(model, fs=FS)
    assert F1_FRACTION == 0.5 and math.isclose(g.f_n, F1_FRACTION * f1, rel_tol=1e-12)
    # the design stage alone would take it further: the cap is what bounds it
    assert ps.design_aismc(stage, fs=FS).f_n > 1.02 * F1_FRACTION * f1
    monkeypatch.setattr(design.DesignModel, "f_cap", property(lambda self: math.inf))
    assert ps.design_aismc(model, fs=FS).f_n > 1.02 * F1_FRACTION * f1


def test_a_design_below_the_cap_is_unchanged(twin, monkeypatch):
    """the twin's identified-style design (f_n about 0.44 f_1) does not reach the cap"""
    p = twin.nominal_params("x")
    model = IdentifiedModel(family="hfm", params=p, dynamics="full", dt=1.0 / FS,
                            dead_time=twin.realism.io_lag_s(FS) - 1.5 / FS, noise_rms=twin.realism.noise_rms)
    g = ps.design_aismc(model, fs=FS)
    assert g.f_n < F1_FRACTION * math.sqrt(p.k / p.m) / (2 * math.pi)
    monkeypatch.setattr(design.DesignModel, "f_cap", property(lambda self: math.inf))
    assert ps.design_aismc(model, fs=FS) == g
