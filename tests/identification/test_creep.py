"""Creep (identification.creep): the lag bank against its closed form, creep gains recovered from
a synthetic creeping record, the logarithmic form, prediction and the JSON round trip."""

import math

import numpy as np
import pytest

from piezostage.identification import HFMEstimator, IdentifiedModel, evaluate_model, load_model
from piezostage.identification.creep import creep_taus, lag_bank, log_taus
from piezostage.models import StageParams

FS = 200.0


def test_lag_bank_matches_the_closed_form():
    dt, tau = 0.01, 0.37
    t = np.arange(500) * dt
    # a ramp from rest: x = t - tau (1 - exp(-t/tau)), exact for an input linear between samples
    x = lag_bank(t, dt, (tau,))[:, 0]
    assert np.max(np.abs(x - (t - tau * (1 - np.exp(-t / tau))))) < 1e-12
    # a step held from the first sample (linear from 1 at t = 0): x -> 1 with time constant tau
    x = lag_bank(np.ones(500), dt, (tau,))[:, 0]
    assert np.max(np.abs(x - (1 - np.exp(-t / tau)))) < 1e-12


def _truth(taus, gains, drive):
    p = StageParams()
    return IdentifiedModel(family="hfm", params=p, dynamics="quasi-static", dt=1 / FS, offset=2e-6,
                           creep_taus=taus, creep_gains=gains, creep_drive=drive)


def _input(n, seed=0):
    t = np.arange(n) / FS
    rng = np.random.default_rng(seed)
    a = 1.2 + 0.5 * np.sin(2 * np.pi * 0.05 * t + rng.uniform(0, 6))
    return 1.5 + a * np.sin(2 * np.pi * (0.7 + 0.2 * rng.random()) * t) * np.minimum(t / 2.0, 1.0)


@pytest.mark.parametrize("drive", ["displacement", "input"])
def test_creep_gains_recovered(drive):
    n = 6000
    taus = creep_taus(3, 1 / FS, n / FS)
    gains = (0.02, 0.0, 0.05) if drive == "displacement" else (2e-8, 1e-7, 3e-7)
    truth = _truth(taus, gains, drive)
    u = _input(n)
    y = truth.simulate(u)
    no_creep = HFMEstimator(dynamics="quasi-static", max_dead_time=0).fit(u, y, dt=1 / FS)
    est = HFMEstimator(dynamics="quasi-static", max_dead_time=0, creep=3, creep_drive=drive).fit(u, y, dt=1 / FS)
    m = est.model_
    assert m.creep_taus == pytest.approx(taus) and m.creep_drive == drive
    scale = max(gains)
    assert np.max(np.abs(np.array(m.creep_gains) - gains)) < 1e-3 * scale
    assert est.metrics_["estimation"]["rmse"] < 1e-3 * no_creep.metrics_["estimation"]["rmse"]
    # a fresh input: the creep model predicts it, the model without creep does not
    u2 = _input(n, seed=3)
    y2 = truth.simulate(u2)
    e_creep = np.sqrt(np.mean((m.simulate(u2) - y2) ** 2))
    e_none = np.sqrt(np.mean((no_creep.model_.simulate(u2) - y2) ** 2))
    assert e_creep < 0.01 * e_none


def test_log_creep_one_gain_and_json_round_trip(tmp_path):
    n = 6000
    taus = log_taus(1 / FS, n / FS)
    truth = _truth(taus, (0.004,) * len(taus), "displacement")
    u = _input(n)
    y = truth.simulate(u)
    est = HFMEstimator(dynamics="quasi-static", max_dead_time=0, creep="log").fit(u, y, dt=1 / FS)
    g = np.array(est.model_.creep_gains)
    assert len(g) == len(taus) and np.all(g == g[0]) and g[0] == pytest.approx(0.004, rel=1e-3)
    # the step response of the bank grows by about the same amount per decade of time
    step = lag_bank(np.ones(200_000), 0.01, taus) @ g
    per_decade = [step[int(10 ** k / 0.01)] - step[int(10 ** (k - 1) / 0.01)] for k in (1, 2, 3)]
    assert max(per_decade) / min(per_decade) < 1.3
    path = est.model_.save(tmp_path / "m.json")
    back = load_model(path)
    assert back.creep_taus == est.model_.creep_taus and back.creep_gains == est.model_.creep_gains
    assert np.allclose(back.simulate(u), est.model_.simulate(u), rtol=0, atol=1e-15)
    met, _ = evaluate_model(back, u, y, dt=1 / FS)
    assert met["rmse"] < 1e-3 * np.std(y)


def test_creep_option_checked():
    with pytest.raises(Exception, match="creep"):
        HFMEstimator(creep=-1).fit(np.sin(np.arange(400) / 10), np.sin(np.arange(400) / 10), dt=0.01)
    assert math.isfinite(creep_taus(2, 0.01, 10.0)[0])
