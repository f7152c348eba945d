"""Input-side hysteresis of hfm (identification.input_play): play radii, weights and the Eq. (6) invariants
recovered from a noise-free record of a stage whose hysteresis sits on the input (radii off the coarse
grid), prediction of a fresh input, the JSON round trip, the inverse, the grid fit and merge of the radius
selection, and the refusals."""

import warnings

import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import IdentificationWarning, ParameterError
from piezostage.identification import HFMEstimator, IdentifiedModel, load_model
from piezostage.identification.input_play import check_input_play, inverse_play, play_input, play_radii
from piezostage.models import Realism

FS = 10_000.0
FAST = dict(n_global=8, n_starts=2, max_nfev=120, max_dead_time=2e-4)
N_PLAY = 4
WEIGHTS = (0.10, 0.08, 0.06, 0.04)
#: the stage's radii, as multiples of the coarse grid's (play_radii): none of them on it, nor on the fine grid
OFF_GRID = (0.8, 1.15, 0.9, 1.1)


def _stage(u_span_source):
    radii = tuple(r * f for r, f in zip(play_radii(u_span_source, N_PLAY), OFF_GRID))
    st = ps.digital_twin(ideal=True)
    return st.replace(realism=st.realism.replace(input_play=tuple(zip(radii, WEIGHTS)))), radii


def _record(stage, excitation, duration):
    res = ps.simulate(stage, excitation=excitation, duration=duration, fs=FS, seed=0)
    return res.u[:, 0].copy(), res.y[:, 0].copy()


@pytest.fixture(scope="module")
def play_fit():
    u0 = ps.simulate(ps.digital_twin(ideal=True), excitation=ps.paper_multi(), duration=0.25, fs=FS).u[:, 0]
    stage, radii = _stage(u0)
    u, y = _record(stage, ps.paper_multi(), 0.25)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IdentificationWarning)
        est = HFMEstimator(dynamics="full", input_hysteresis="play", n_play=N_PLAY, **FAST).fit(u, y, dt=1 / FS)
        est.caught_ = [w for w in caught if issubclass(w.category, IdentificationWarning)]
        plain = HFMEstimator(dynamics="full", **FAST).fit(u, y, dt=1 / FS)  # warns too (expected)
    return stage, radii, u, y, est, plain


def test_play_radii_weights_and_invariants_recovered(play_fit):
    """radii off the grid are found (before the radius selection they sat on the coarse grid, up to 20 %
    off here); measured 2026-12-23: radii within 2.3 %, weights within 0.006"""
    stage, radii, u, y, est, plain = play_fit
    m = est.model_
    assert [r for r, _ in m.input_play] == pytest.approx(radii, rel=0.04)
    assert [w for _, w in m.input_play] == pytest.approx(WEIGHTS, abs=0.01)
    assert m.provenance["input_play_radii"] == [r for r, _ in m.input_play]
    # the static map and the hysteresis-friction's shape (what 16/20 Hz determine)
    p, q = m.params, stage.true_params("x")
    assert p.g_u / p.k == pytest.approx(q.g_u / q.k, rel=0.005)
    assert p.beta0 / p.k == pytest.approx(q.beta0 / q.k, rel=0.01)
    assert p.sigma1 == pytest.approx(q.sigma1, rel=0.01)
    # the paper's structure alone cannot absorb the input-side hysteresis
    assert est.metrics_["estimation"]["rmse"] < 0.1 * plain.metrics_["estimation"]["rmse"]
    assert "input_play" in m.provenance["fixed"]
    # the model states whether the record determines its resonance, and warns when it does not
    res = m.provenance["resonance"]
    assert res["determined"] == (res["signature_m"] >= 3.0 * res["residual_rms_m"])
    assert bool(est.caught_) == (not res["determined"])


def test_play_model_predicts_a_fresh_input_and_round_trips(play_fit, tmp_path):
    stage, _, _, _, est, plain = play_fit
    uv, yv = _record(stage, ps.paper_sine(), 0.2)
    e_play = np.sqrt(np.mean((est.predict(uv) - yv) ** 2))
    e_plain = np.sqrt(np.mean((plain.predict(uv) - yv) ** 2))
    assert e_play < 0.2 * e_plain
    back = load_model(est.model_.save(tmp_path / "play.json"))
    assert back.input_play == est.model_.input_play
    np.testing.assert_allclose(back.simulate(uv), est.predict(uv), rtol=0, atol=1e-15)


def test_play_input_matches_the_twin_operator_and_its_inverse():
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(0, 0.2, 400)).clip(0, 7.5)
    plays = ((0.25, 0.1), (0.6, 0.08), (1.2, 0.06))
    w, _ = play_input(u, 0.0, plays)
    # the same operator as the twin's input chain: w0 u + sum w_i play_i
    F = np.zeros(3)
    ref = []
    for uk in u:
        F = np.clip(F, uk - np.array([0.25, 0.6, 1.2]), uk + np.array([0.25, 0.6, 1.2]))
        ref.append((1 - 0.24) * uk + F @ np.array([0.1, 0.08, 0.06]))
    np.testing.assert_allclose(w, ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(inverse_play(plays).simulate(w), u, rtol=0, atol=1e-12)


def test_merge_plays_runs_ward_and_limit():
    from piezostage.identification.input_play import merge_plays

    r = np.arange(1, 11) * 0.1
    w = np.array([0, 0.05, 0.05, 0, 0, 0.1, 0, 0.02, 0, 1e-6])
    # contiguous runs become one play at the weighted radius; a weight below MERGE_TOL x the sum is zero
    np.testing.assert_allclose(merge_plays(r, w, 6), [(0.25, 0.1), (0.6, 0.1), (0.8, 0.02)], rtol=1e-12)
    # too many: the merge that moves the least weighted radius (the small 0.02 joins its neighbour)
    np.testing.assert_allclose(merge_plays(r, w, 2), [(0.25, 0.1), ((0.6 * 0.1 + 0.8 * 0.02) / 0.12, 0.12)], rtol=1e-12)
    assert merge_plays(r, np.zeros(10), 2) == ()
    with pytest.raises(ParameterError, match="increasing"):
        merge_plays(r[::-1], w, 2)


def test_fit_play_grid_solves_the_bounded_problem():
    """a linear output error: the bounded least-squares solution (weights >= 0) in one step, the sum bound held"""
    from scipy.optimize import lsq_linear

    from piezostage.identification.input_play import fit_play_grid

    rng = np.random.default_rng(0)
    A = rng.normal(size=(200, 8))
    b = A @ np.array([0.1, 0, 0.05, 0, 0, 0.2, 0, 0.01]) + rng.normal(0, 0.01, 200) - 0.3 * A[:, 1]
    w, cost, nev = fit_play_grid(lambda w: A @ w - b, 8)
    ref = lsq_linear(A, b, bounds=(0, np.inf)).x
    np.testing.assert_allclose(w, ref, atol=1e-6)
    assert cost == pytest.approx(float(np.sum((A @ ref - b) ** 2)), rel=1e-9) and w[1] == 0.0
    w2, _, _ = fit_play_grid(lambda w: A @ w - 10 * b, 8, max_sum=0.5)
    assert w2.sum() <= 0.5 + 1e-12 and np.all(w2 >= 0)


def test_refusals():
    with pytest.raises(ParameterError, match="input_hysteresis"):
        HFMEstimator(input_hysteresis="bouc").fit(np.linspace(0, 1, 3000), np.linspace(0, 1e-6, 3000), dt=1e-4)
    with pytest.raises(ParameterError, match="sum to less than 1"):
        check_input_play(((0.1, 0.6), (0.2, 0.5)))
    with pytest.raises(ParameterError, match="radius > 0"):
        IdentifiedModel(family="hfm", params=ps.StageParams(), dynamics="full", dt=1e-4, input_play=((0.0, 0.1),))
    with pytest.raises(ParameterError, match="constant"):
        play_radii(np.ones(10), 3)


def test_resonance_trust_criterion():
    from piezostage.identification.hfm import RESONANCE_SIGNATURE, resonance_trust
    from piezostage.identification.problem import Problem

    t = np.arange(5000) / FS
    u = 3 - 1.8 * np.cos(2 * np.pi * 20 * t)          # band limit 20 Hz
    y = 1e-5 * u                                       # spread 36 um
    prob = Problem(u, y, 1 / FS)
    p = ps.StageParams()                               # f1 = 964 Hz: signature (20/964)^2 x 36 um = 15.5 nm
    sig = (20.0 / (np.sqrt(p.k / p.m) / (2 * np.pi))) ** 2 * np.ptp(y)
    ok = resonance_trust(prob, p, sig / RESONANCE_SIGNATURE / 1.01)
    bad = resonance_trust(prob, p, sig / RESONANCE_SIGNATURE * 1.01)
    assert ok["determined"] and not bad["determined"]
    assert ok["signature_m"] == pytest.approx(sig, rel=1e-9)
    assert "NOT determined" in bad["statement"] and "broadband" in bad["statement"]
    # the bound: the resonance whose signature equals the threshold (a fitted resonance there is borderline)
    at_bound = p.replace(m=p.k / (2 * np.pi * bad["f1_bound_hz"]) ** 2)
    edge = resonance_trust(prob, at_bound, sig / RESONANCE_SIGNATURE * 1.01)
    assert edge["signature_m"] == pytest.approx(RESONANCE_SIGNATURE * sig / RESONANCE_SIGNATURE * 1.01, rel=1e-9)
    assert bad["f1_bound_hz"] < bad["f1_hz"] < ok["f1_bound_hz"]


def test_design_refuses_a_model_whose_resonance_is_not_determined():
    """without the record's lower bound of the resonance (a model saved before it was recorded) the design refuses"""
    from piezostage.errors import DesignError

    model = IdentifiedModel(family="hfm", params=ps.StageParams(), dynamics="full", dt=1 / FS,
                            provenance={"resonance": {"determined": False, "statement": "the fitted first resonance "
                                                      "3745 Hz is NOT determined by the record"}})
    for design in (ps.design_aismc, ps.design_pid):
        with pytest.raises(DesignError, match="not determined"):
            design(model, fs=FS)


def test_design_assumes_the_resonance_above_the_records_bound():
    """an undetermined resonance with its bound f_b: the design model's resonance is sqrt(2) f_b (static map
    kept), the auto-design's check stages are at f_b and 2 f_b, with a warning, for AISMC and PID; the model's
    input plays reach both gain sets"""
    from piezostage.controllers.design import RESONANCE_SPREAD, design_model

    p = ps.StageParams()
    plays = ((0.5, 0.1), (1.5, 0.05))
    model = IdentifiedModel(family="hfm", params=p.replace(m=p.m / 25), dynamics="full", dt=1 / FS,
                            input_play=plays,
                            provenance={"resonance": {"determined": False, "f1_bound_hz": 700.0, "statement": "x"}})
    with pytest.warns(IdentificationWarning, match="assumes it between 700 and 1400 Hz"):
        dm = design_model(model, FS)
    f1 = lambda q: np.sqrt(q.k / q.m) / (2 * np.pi)  # noqa: E731
    assert f1(dm.params) == pytest.approx(700.0 * np.sqrt(RESONANCE_SPREAD))
    assert [f1(st.x) for st in dm.check_stages] == pytest.approx([700.0, 700.0 * RESONANCE_SPREAD])
    assert dm.params.g_u / dm.params.k == p.g_u / p.k and dm.params.c == p.c
    with pytest.warns(IdentificationWarning):
        g = ps.design_aismc(model, fs=FS, auto=False)
        pid = ps.design_pid(model, fs=FS)
    assert g.model.m == pytest.approx(dm.params.m) and g.input_play == plays and pid.input_play == plays
