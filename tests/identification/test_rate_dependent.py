"""Rate-dependent Prandtl-Ishlinskii (issue 13 item 5): the compiled rate-dependent plays against a
plain-Python loop, a fit on two rates that predicts a third better than the rate-independent
operator, no rate dependence found in a rate-independent record, MODEL.json, select_model, CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from piezostage.cli import app
from piezostage.identification import (PrandtlIshlinskiiEstimator, RateDependentPI, evaluate_model, load_model,
                                       select_model, spans_rates)
from piezostage.identification.prandtl_ishlinskii import rate_play_outputs
from piezostage.identification.select import default_candidates
from piezostage.models.hysteresis import play_outputs
from piezostage.testing import rate_kit_record

TRAIN = ((1, 2), (20, 20))  # (f [Hz], periods): 1 Hz then 20 Hz, one record from rest
OPTS = dict(n_operators=8, max_dead_time=5 / 5000.0)


def _reference(u, r, c, dt, states, u_before):
    """plain-Python rate-dependent plays: radius r_i (1 + c |u_k - u_k-1| / dt)"""
    s = list(states)
    out = np.empty((len(u), len(r)))
    up = u_before
    for k, uk in enumerate(u):
        g = 1.0 + c * abs(uk - up) / dt
        up = uk
        for i, ri in enumerate(r):
            s[i] = min(max(s[i], uk - ri * g), uk + ri * g)
            out[k, i] = s[i]
    return out


def test_kernel_equals_a_plain_python_loop():
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(0, 0.2, 3000))
    r = np.array([0.05, 0.3, 0.9, 2.0])
    st = rng.normal(0, 0.5, 4)
    got = rate_play_outputs(u, r, 2e-3, 1e-3, states=st, u_before=0.1)
    ref = _reference(u, r, 2e-3, 1e-3, st, 0.1)
    assert np.max(np.abs(got - ref)) <= 1e-14 * np.max(np.abs(ref))
    # the radii do grow: not the rate-independent plays
    assert np.max(np.abs(got - play_outputs(u, r))) > 0.1


def test_zero_rate_coefficient_is_the_rate_independent_operator():
    u = rate_kit_record(TRAIN)[0]
    r = np.array([0.2, 0.7, 1.9])
    assert np.array_equal(rate_play_outputs(u, r, 0.0, 2e-4), play_outputs(u, r))


@pytest.fixture(scope="module")
def fits():
    u, y, dt = rate_kit_record(TRAIN)
    ri = PrandtlIshlinskiiEstimator(**OPTS).fit(u, y, dt=dt)
    rd = PrandtlIshlinskiiEstimator(rate_dependent=True, **OPTS).fit(u, y, dt=dt)
    return u, y, dt, ri, rd


def test_two_rates_predict_an_unseen_third_better(fits):
    u, y, dt, ri, rd = fits
    assert isinstance(rd.model_.params, RateDependentPI) and not isinstance(ri.model_.params, RateDependentPI)
    grow = rd.model_.provenance["rate_dependence"]["radius_growth_at_largest_rate"]
    assert 0.1 < grow < 0.4  # the loop widens with rate (the truth: 19 % at 20 Hz, with a 0.1 ms lag besides)
    uv, yv, _ = rate_kit_record(((100, 10),), seed=5)  # 100 Hz: five times the fastest rate fitted
    e_ri = evaluate_model(ri.model_, uv, yv, dt=dt)[0]["rmse"]
    e_rd = evaluate_model(rd.model_, uv, yv, dt=dt)[0]["rmse"]
    assert e_rd < 0.5 * e_ri, (e_rd, e_ri)


def test_no_rate_dependence_found_where_there_is_none():
    u, y, dt = rate_kit_record(TRAIN, rate_dependent=False, lag_s=0.0)
    rd = PrandtlIshlinskiiEstimator(rate_dependent=True, **OPTS).fit(u, y, dt=dt)
    assert rd.model_.provenance["rate_dependence"]["radius_growth_at_largest_rate"] < 0.02
    est = select_model(u, y, dt=dt, candidates=[("prandtl-ishlinskii", OPTS),
                                                ("prandtl-ishlinskii", {**OPTS, "rate_dependent": True})])
    ri_row, rd_row = est.selection_
    assert rd_row["label"] == "rate-dependent prandtl-ishlinskii"
    # chosen or not, it predicts the held-out part no better than 2 % beyond the rate-independent operator
    assert not rd_row["selected"] or rd_row["validation_rmse"] > 0.98 * ri_row["validation_rmse"]


def test_model_json_round_trip_and_predict(fits, tmp_path):
    u, y, dt, _, rd = fits
    p = rd.model_.save(tmp_path / "MODEL.json")
    d = json.loads(p.read_text())
    assert d["parameters"]["rate_time"]["unit"] == "s/V"
    m = load_model(p)
    assert m.params == rd.model_.params
    assert np.array_equal(m.predict(u), rd.predict(u))
    assert rd.model_.invariants()["rate_time"] == rd.model_.params.rate_time


def test_candidates_include_it_only_for_records_at_more_than_one_rate():
    multi = rate_kit_record(TRAIN)[0]
    single = rate_kit_record(((1, 4),))[0]
    assert spans_rates(multi) and not spans_rates(single)
    assert ("prandtl-ishlinskii", {"rate_dependent": True}) in default_candidates(multi)
    assert all(not o.get("rate_dependent") for _, o in default_candidates(single))


def test_bad_rate_time_refused():
    from piezostage.errors import ParameterError
    from piezostage.models.hysteresis import PrandtlIshlinskii

    with pytest.raises(ParameterError, match="rate_time"):
        RateDependentPI(PrandtlIshlinskii.from_arrays(1.0, (0.5,), (1.0,)), -1.0)
    u, y, dt = rate_kit_record(((1, 2),))
    with pytest.raises(ParameterError, match="rate_dependent"):
        PrandtlIshlinskiiEstimator(rate_dependent="yes", **OPTS).fit(u, y, dt=dt)


def test_cli(tmp_path):
    u, y, dt = rate_kit_record(TRAIN)
    rec = tmp_path / "rec.csv"
    np.savetxt(rec, np.column_stack((np.arange(u.size) * dt, u, y * 1e6)), delimiter=",", header="t,u_V,y_um",
               comments="")
    r = CliRunner().invoke(app, ["identify", str(rec), "--family", "hfm", "--rate-dependent", "--input", "u_V",
                                 "--output", "y_um", "--output-unit", "um", "--out", str(tmp_path / "M.json")])
    assert r.exit_code != 0 and "--rate-dependent needs --family prandtl-ishlinskii" in r.output
    assert "Traceback" not in r.output
    r = CliRunner().invoke(app, ["identify", str(rec), "--family", "prandtl-ishlinskii", "--rate-dependent",
                                 "--input", "u_V", "--output", "y_um", "--output-unit", "um", "--quiet",
                                 "--out", str(tmp_path / "M.json")])
    assert r.exit_code == 0, r.output
    m = load_model(tmp_path / "M.json")
    assert isinstance(m.params, RateDependentPI) and m.params.rate_time > 0
    assert m.provenance["options"]["rate_dependent"] is True
