import json

import numpy as np
import pytest

import piezostage as ps
from piezostage import DesignError, ParameterError
from piezostage.scale import Uncertainty, grid_points, monte_carlo, sweep
from piezostage.tuning import Designer

FS = 10_000.0   # as conftest.py
DURATION = 0.06
UNC = Uncertainty({"m": 0.1, "k": 0.1})


def test_grid_points_is_the_cartesian_product_last_name_fastest():
    assert grid_points({"a": [1, 2], "b": (3, 4)}) == [{"a": 1, "b": 3}, {"a": 1, "b": 4}, {"a": 2, "b": 3},
                                                       {"a": 2, "b": 4}]
    for bad in ({}, {"a": []}, {"a": 3}, [], "a=1"):
        with pytest.raises(ParameterError):
            grid_points(bad)


def test_gain_sweep_points_equal_monte_carlo_of_their_controller(twin, reference, tmp_path):
    base = ps.design_pid(twin, fs=FS)
    designer = Designer(kind="gains", base=base)
    kis = [0.5 * base.ki, base.ki]
    res = sweep(designer, {"ki": kis}, reference=reference, duration=DURATION, uncertainty=UNC, draws=4, seed=2,
                chunk_draws=3, out=tmp_path / "sw")
    assert res.metrics["e_rms_nm"].shape == (2, 4) and list(res.design_status) == ["ok", "ok"]
    for i, ki in enumerate(kis):
        ctrl = ps.PID(ps.PIDGains(**{**{f: getattr(base, f) for f in base.__dataclass_fields__}, "ki": ki}))
        mc = monte_carlo(ctrl, UNC, reference=reference, duration=DURATION, draws=4, seed=2)
        assert np.array_equal(res.metrics["e_rms_nm"][i], mc.metrics["e_rms_nm"])
    assert not np.array_equal(res.metrics["e_rms_nm"][0], res.metrics["e_rms_nm"][1])
    q95 = [np.quantile(res.metrics["e_max_permille"][i], 0.95) for i in range(2)]
    assert res.best("e_max_permille", "q95") == int(np.argmin(q95))
    rows = (tmp_path / "sw" / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("ki,design_status,n_failed,e_rms_permille_mean") and len(rows) == 3
    assert len((tmp_path / "sw" / "draws.csv").read_text().splitlines()) == 1 + 8
    doc = json.loads((tmp_path / "sw" / "summary.json").read_text())
    assert doc["points"][1]["values"] == {"ki": kis[1]}


def test_failed_design_is_recorded_and_the_sweep_goes_on(twin, reference):
    designer = Designer(kind="aismc", model=twin, fs=FS, fixed={"auto": False})
    res = sweep(designer, {"a": [2000.0, 5000.0]}, reference=reference, duration=DURATION, draws=2)
    assert res.design_status[0] == "ok"
    assert res.design_status[1].startswith("DesignError") and "a*T_s" in res.design_status[1]
    assert np.all(res.status[1] == "design_failed") and np.all(np.isnan(res.metrics["e_rms_nm"][1]))
    assert np.all(np.isfinite(res.metrics["e_rms_nm"][0]))
    assert res.best() == 0 and res.point_summary(1) is None


def test_sweep_on_dask_equals_local(twin, reference):
    distributed = pytest.importorskip("distributed")
    designer = Designer(kind="aismc", model=twin, fs=FS, fixed={"auto": False})
    grid = {"bandwidth": [150.0, 250.0]}
    local = sweep(designer, grid, reference=reference, duration=DURATION, uncertainty=UNC, draws=3, chunk_draws=2)
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        remote = sweep(designer, grid, reference=reference, duration=DURATION, uncertainty=UNC, draws=3,
                       chunk_draws=1, backend=client)
    for k in local.metrics:
        assert np.array_equal(local.metrics[k], remote.metrics[k], equal_nan=True)


def test_sweep_bad_input(twin, reference):
    with pytest.raises(ParameterError, match="design must be callable"):
        sweep("aismc", {"a": [1]}, reference=reference, duration=DURATION)
    with pytest.raises(ParameterError, match="kind must be one of"):
        Designer(kind="lqg", model=twin)
    with pytest.raises(ParameterError, match="PIDGains has the fields"):
        sweep(Designer(kind="gains", base=ps.PIDGains(fs=FS)), {"gain": [1.0]}, reference=reference,
              duration=DURATION)
    with pytest.raises(DesignError, match="every one of the 1 grid point designs failed"):
        sweep(Designer(kind="aismc", model=twin, fs=FS, fixed={"auto": False}), {"a": [9000.0]},
              reference=reference, duration=DURATION)
