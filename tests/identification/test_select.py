"""Model selection by validation (identification.select_model): the true structure is picked on
synthetic records, every candidate's validation error is reported, a second record can validate."""

import numpy as np
import pytest

from piezostage.errors import ParameterError
from piezostage.identification import IdentifiedModel, select_model
from piezostage.identification.creep import log_taus
from piezostage.models import StageParams

FS = 200.0
N = 5000


def _input(n, seed=0):
    t = np.arange(n) / FS
    rng = np.random.default_rng(seed)
    a = 1.2 + 0.5 * np.sin(2 * np.pi * 0.05 * t + rng.uniform(0, 6))
    return 1.5 + a * np.sin(2 * np.pi * (0.7 + 0.2 * rng.random()) * t) * np.minimum(t / 2.0, 1.0)


def _truth(creep: bool, n=N):
    taus = log_taus(1 / FS, n / FS) if creep else ()
    return IdentifiedModel(family="hfm", params=StageParams(), dynamics="quasi-static", dt=1 / FS,
                           creep_taus=taus, creep_gains=(2e-8,) * len(taus), creep_drive="input")


CANDIDATES = [("linear", {}), ("prandtl-ishlinskii", {"n_operators": 6}), ("hfm", {}),
              ("hfm", {"creep": "log", "creep_drive": "input"})]


@pytest.mark.parametrize("creep", [False, True])
def test_auto_picks_the_true_structure(creep):
    u = _input(N)
    y = _truth(creep).simulate(u) + 1e-10 * np.random.default_rng(1).standard_normal(N)
    est = select_model(u, y, dt=1 / FS, candidates=CANDIDATES, dynamics="quasi-static", max_dead_time=0)
    sel = est.selection_
    assert [r["label"] for r in sel] == ["linear", "prandtl-ishlinskii", "hfm", "hfm + log creep (input)"]
    chosen = [r for r in sel if r["selected"]]
    assert len(chosen) == 1 and chosen[0]["label"] == ("hfm + log creep (input)" if creep else "hfm")
    assert est.model_.family == "hfm" and bool(est.model_.creep_taus) == creep
    assert est.model_.provenance["selection"]["selected"] == chosen[0]["label"]
    # the validation errors are what select_model says: the chosen one predicts held-out data best
    errs = {r["label"]: r["validation_rmse"] for r in sel}
    assert errs[chosen[0]["label"]] == min(errs.values())
    assert errs["linear"] > 10 * errs[chosen[0]["label"]]


def test_selection_on_a_second_record():
    u, u2 = _input(N), _input(N, seed=4)
    truth = _truth(False)
    est = select_model(u, truth.simulate(u), dt=1 / FS, candidates=CANDIDATES[:3], dynamics="quasi-static",
                       max_dead_time=0, validation=(u2, truth.simulate(u2)))
    assert est.model_.family == "hfm"
    assert "second record" in est.model_.provenance["selection"]["method"]


def test_bad_candidates():
    u = _input(600)
    with pytest.raises(ParameterError, match="unknown model family"):
        select_model(u, u, dt=1 / FS, candidates=[("nope", {})])
    with pytest.raises(ParameterError, match="empty"):
        select_model(u, u, dt=1 / FS, candidates=[])
