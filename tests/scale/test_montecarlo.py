import json
import subprocess
import sys

import numpy as np
import pytest

import piezostage as ps
from piezostage import ConfigError, ParameterError
from piezostage.simulation.metrics import tracking_metrics
from piezostage.models._kernels import fastest_rate, pack_plant
from piezostage.scale import Uncertainty, monte_carlo

FS = 10_000.0   # as conftest.py
DURATION = 0.06

UNC = Uncertainty({"m": 0.1, "k": 0.1, "beta0": 0.2, "T": (0.05, "uniform")})


def _same(a, b):
    assert np.array_equal(a.draw, b.draw)
    assert np.array_equal(a.status, b.status)
    for k in a.metrics:
        assert np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True), k
    for k in a.params:
        assert np.array_equal(a.params[k], b.params[k]), k


@pytest.fixture(scope="module")
def base(aismc, reference):
    return monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=3, chunk_draws=7)


def test_chunking_does_not_change_any_draw(base, aismc, reference):
    for chunk in (1, 3):
        _same(base, monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=3, chunk_draws=chunk))
    head = monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=4, seed=3, chunk_draws=2)
    assert np.array_equal(head.metrics["e_rms_nm"], base.metrics["e_rms_nm"][:4])
    other = monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=4, seed=4)
    assert not np.array_equal(other.metrics["e_rms_nm"], head.metrics["e_rms_nm"])


def test_process_pool_gives_the_same_draws(base, aismc, reference):
    _same(base, monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=3, chunk_draws=3,
                            workers=2))


def test_dask_gives_the_same_draws_and_reports_progress(base, aismc, reference):
    distributed = pytest.importorskip("distributed")
    seen = []
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        res = monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=3, chunk_draws=2,
                          backend=client, progress=lambda d, t: seen.append((d, t)))
    _same(base, res)
    assert seen[0] == (0, 7) and seen[-1] == (7, 7) and len(seen) == 5
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_one_draw_equals_a_plain_simulate_of_its_plant(aismc, reference, twin):
    realism = twin.realism.replace(noise_rms=0.0, mismatch=None)   # noise streams of the two paths differ
    res = monte_carlo(aismc, UNC, reference=reference, duration=0.1, draws=3, seed=11, realism=realism, plant=twin)
    b = 2
    plant = UNC.draw(twin.nominal_params("x"), 11, b)
    assert res.plant(b) == plant
    stage = ps.Stage(x=plant, y=plant, z=plant, realism=realism)
    run = ps.simulate(stage, controller=aismc, reference=reference, duration=0.1, fs=FS)
    m = tracking_metrics(run.t, run.r[:, 0], run.x[:, 0], run.y[:, 0], run.u[:, 0], t_start=0.05)
    for k in ("e_rms_permille", "e_max_permille", "e_rms_nm", "e_max_nm"):
        assert res.metrics[k][b] == pytest.approx(m[k], rel=1e-9), k
    w = run.t >= 0.05 - 1e-12
    sat = np.mean((run.u[w, 0] <= plant.u_min + 1e-4) | (run.u[w, 0] >= plant.u_max - 1e-4))
    assert res.metrics["sat_frac"][b] == pytest.approx(sat)
    assert res.metrics["du_std_mV"][b] == pytest.approx(m["du_std_mV"], rel=1e-9)


def test_summary_and_files(base, tmp_path):
    s = base.summary()
    e = base.metrics["e_max_permille"]
    assert s["n_draws"] == 7 and s["n_ok"] == int(base.ok.sum())
    assert s["metrics"]["e_max_permille"]["max"] == np.max(e[base.ok])
    assert s["metrics"]["e_max_permille"]["worst_draw"] == base.worst() == int(np.argmax(np.where(base.ok, e, -1)))
    assert s["metrics"]["e_rms_nm"]["q50"] == pytest.approx(np.median(base.metrics["e_rms_nm"][base.ok]))
    base.to_csv(tmp_path / "d.csv")
    lines = (tmp_path / "d.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert head[:3] == ["draw", "status", "fail_step"]
    assert {"m_kg", "k_N_per_m", "beta0_N_per_m", "T_N_per_V", "e_rms_permille", "e_max_nm"} <= set(head)
    assert len(lines) == 8
    col = head.index("m_kg")
    assert float(lines[3].split(",")[col]) == pytest.approx(base.params["m"][2], rel=1e-9)
    base.to_json(tmp_path / "s.json")
    doc = json.loads((tmp_path / "s.json").read_text())
    assert doc["summary"]["n_draws"] == 7 and doc["spec"]["uncertainty"]["spreads"]["T"]["distribution"] == "uniform"


def test_the_summary_tells_success_from_accuracy(base):
    """the probability of missing the tolerance (e_max above it, or a failed run), with the exact 95 %
    interval, next to the probability of a failed run"""
    from dataclasses import replace

    from scipy.stats import binomtest

    e = base.metrics["e_max_permille"]
    assert base.ok.all() and base.tolerance == 10.0
    for tol in (0.5 * float(np.min(e)), float(np.median(e)), 2.0 * float(np.max(e))):
        s = replace(base, tolerance=tol).summary()
        t = s["tolerance"]
        k = int(np.sum(e > tol))
        assert t["metric"] == "e_max_permille" and t["permille"] == tol and t["n_exceeding"] == k
        assert t["exceeding_draws"] == [int(d) for d in base.draw[e > tol]]
        ci = binomtest(k, base.n_draws).proportion_ci(0.95, method="exact")
        assert t["exceedance_probability"]["estimate"] == k / base.n_draws
        assert t["exceedance_probability"]["ci95"] == pytest.approx([ci.low, ci.high], rel=1e-9, abs=1e-12)
        assert s["failure_probability"]["estimate"] == 0.0   # every run ended: success is not accuracy
    assert replace(base, tolerance=0.5 * float(np.min(e))).summary()["tolerance"]["n_exceeding"] == base.n_draws
    with pytest.raises(ParameterError, match="tolerance"):
        replace(base, tolerance=-1.0)


def test_unresolvable_draws_are_a_result_not_a_crash(aismc, reference):
    """with few RK4 substeps the stiffest draws cannot be integrated: they get a status, the rest run"""
    base_p = ps.digital_twin().nominal_params("x")
    # a stiffer nominal plant whose resonance one RK4 step per sample resolves with ~7 % to spare
    nom = base_p.replace(k=(1.4 * FS) ** 2 * base_p.m - 2 * base_p.beta0 * base_p.sigma0)
    realism = ps.Realism.ideal()
    substeps = 1
    assert fastest_rate(pack_plant(nom, realism)) / FS == pytest.approx(1.4)
    unc = Uncertainty({"k": (0.3, "uniform"), "m": (0.3, "uniform")})
    res = monte_carlo(aismc, unc, reference=reference, duration=DURATION, draws=12, plant=nom, substeps=substeps,
                      seed=1)
    bad = res.status == "unresolved"
    assert bad.any() and (~bad).any()
    assert np.all(np.isnan(res.metrics["e_rms_nm"][bad])) and np.all(np.isfinite(res.metrics["e_rms_nm"][~bad]))
    stiff = np.array([fastest_rate(pack_plant(res.plant(b), realism)) for b in res.draw])
    assert np.array_equal(bad, stiff / FS / substeps > 1.5)
    s = res.summary()
    assert s["n_failed"] == int(bad.sum()) and s["failed_draws"]["unresolved"] == [int(b) for b in res.draw[bad]]
    assert 0 < s["failure_probability"]["ci95"][0] < s["failure_probability"]["estimate"] < s["failure_probability"]["ci95"][1]
    assert s["tolerance"]["n_exceeding"] >= s["n_failed"]   # a failed run misses the tolerance too
    assert set(s["failed_draws"]["unresolved"]) <= set(s["tolerance"]["exceeding_draws"])


class _Stop(Exception):
    pass


def test_interrupted_study_resumes_to_the_same_result(aismc, reference, tmp_path, base):
    out = tmp_path / "study"

    def stop_after_two(done, total):
        if done >= 4:
            raise _Stop

    with pytest.raises(_Stop):
        monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=3, chunk_draws=2, out=out,
                    progress=stop_after_two)
    chunks = sorted(p.name for p in (out / "chunks").iterdir())
    assert chunks == ["p0000_d000000000-000000002.npz", "p0000_d000000002-000000004.npz"]
    assert not (out / "draws.csv").exists() and not list(out.rglob(".*tmp"))
    with pytest.raises(ConfigError, match="resume"):
        monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=3, chunk_draws=2, out=out)
    with pytest.raises(ConfigError, match="seed"):
        monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=4, chunk_draws=2, out=out,
                    resume=True)
    seen = []
    res = monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=7, seed=3, chunk_draws=2, out=out,
                      resume=True, progress=lambda d, t: seen.append(d))
    assert seen == [4, 6, 7]
    _same(base, res)
    assert (out / "draws.csv").exists() and json.loads((out / "summary.json").read_text())["summary"]["n_draws"] == 7
    more = monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=9, seed=3, chunk_draws=2, out=out,
                       resume=True)
    assert np.array_equal(more.metrics["e_rms_nm"][:7], base.metrics["e_rms_nm"])
    fresh = monte_carlo(aismc, UNC, reference=reference, duration=DURATION, draws=2, seed=3, out=out, overwrite=True)
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["p0000_d000000000-000000002.npz"]
    assert fresh.n_draws == 2


@pytest.mark.parametrize("kw, words", [
    (dict(draws=0), ["draws", ">= 1"]),
    (dict(window=1.0), ["window", "1 s"]),
    (dict(fs=20000.0), ["10000 Hz", "fs=20000"]),
    (dict(backend="nowhere"), ["backend", "'nowhere'"]),
    (dict(backend=3), ["backend", "int"]),
    (dict(workers=0), ["workers", ">= 1"]),
    (dict(uncertainty={"psi1": 0.1}), ["psi1", "nominal value 0"]),
    (dict(reference=0.0), ["reference is 0"]),
    (dict(resume=True), ["resume=True needs out="]),
    (dict(plant="twin"), ["plant", "str"]),
])
def test_bad_input_is_a_clear_error(aismc, reference, kw, words):
    args = dict(uncertainty=UNC, reference=reference, duration=DURATION, draws=2)
    args.update(kw)
    with pytest.raises(ParameterError) as exc:
        monte_carlo(aismc, args.pop("uncertainty"), **args)
    for w in words:
        assert w in str(exc.value)


def test_controller_must_be_a_controller(reference):
    with pytest.raises(ParameterError, match="controller"):
        monte_carlo("aismc.json", UNC, reference=reference, duration=DURATION)


def test_dask_is_not_imported_by_the_package(tmp_path):
    code = ("import sys, piezostage, piezostage.scale, piezostage._cli.montecarlo; "
            "assert 'distributed' not in sys.modules and 'dask' not in sys.modules, 'dask imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path)
