"""Controller files: the round trip gives a controller with identical outputs; clear errors otherwise."""

import json

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.aismc import AISMC, AISMCGains
from piezostage.controllers.baselines import design_pid, design_smc
from piezostage.controllers.serialization import FORMAT, field_units, load_controller, load_gains, save_controller
from piezostage.controllers.smc import SMC, SMCPI, SMCPIGains
from piezostage.errors import DataError, ParameterError

P = ps.digital_twin().nominal_params("x")


def _gain_sets():
    smc = design_smc(P, fs=20e3)
    pi = SMCPIGains(smc=smc.replace(K=96.0), pi_p0=1.4, pi_weights=(0.0, -0.15, -0.03), pi_thresholds=(0.0, 0.2, 0.4),
                    pi_offset=-0.04, span=(10e-6, 40e-6))
    return {
        "aismc": AISMCGains(model=P, fs=20e3),
        "aismc-fixed-time": AISMCGains(model=P, fs=10e3, mode="fixed-time", a=2500.0, p_o=6000.0),
        "pid": design_pid(P, fs=20e3),
        "pid-no-ff": ps.PIDGains(fs=50e3, kp=1.0, ki=2e7, kd=0.01, feedforward=None),
        "smc": smc,
        "smc-sign": smc.replace(phi=0.0),
        "smc-pi": pi,
    }


GAINS = _gain_sets()
CLASSES = {"aismc": AISMC, "pid": ps.PID, "smc": SMC, "smc-pi": SMCPI}


def _outputs(c, n=400):
    t = np.arange(n) * c.dt
    r, rd, rdd = ps.multi_reference().evaluate(t)
    y = r + 1e-7 * np.sin(2 * np.pi * 300 * t) - 2e-7
    out = [c.step(y[k], r[k], rd[k], rdd[k]) for k in range(n // 2)]
    out += [c.step(y[k], r[k]) for k in range(n // 2, n)]          # derived derivatives too
    out.append(c.step(float("nan"), r[-1]))                        # safe action
    return np.array(out), c.state


@pytest.mark.parametrize("name", list(GAINS))
def test_round_trip_identical_outputs(tmp_path, name):
    g = GAINS[name]
    kind = "smc-pi" if name == "smc-pi" else name.split("-")[0]
    original = CLASSES[kind](g)
    path = save_controller(original if name != "smc" else g, tmp_path / "c.json")   # controller or gains
    loaded = load_controller(path)
    assert type(loaded) is type(original) and loaded.gains == g and loaded.dt == original.dt
    u0, s0 = _outputs(original)
    u1, s1 = _outputs(loaded)
    assert np.array_equal(u0, u1) and np.array_equal(s0, s1)
    assert np.array_equal(loaded.kernel.params, original.kernel.params)
    assert load_gains(path) == g
    assert not list(tmp_path.glob(".*tmp"))


@pytest.mark.parametrize("name", ["aismc", "pid", "smc-pi"])
def test_file_contents(tmp_path, name):
    g = GAINS[name]
    path = save_controller(g, tmp_path / "c.json", meta={"note": "test"})
    d = json.loads(path.read_text())
    assert d["format"] == FORMAT and d["format_version"] == 1 and d["piezostage_version"] == ps.__version__
    assert d["kind"] == name and d["fs"] == g.fs and d["meta"] == {"note": "test"}
    assert d["model"] == P.to_dict() and set(d["model_units"]) == set(P.to_dict())
    flat = set(d["gains"]) - {"model", "feedforward", "smc"}
    if name == "smc-pi":
        flat |= {f"smc.{k}" for k in d["gains"]["smc"] if k != "model"}
    assert flat <= set(d["units"]), f"gains without units: {flat - set(d['units'])}"
    assert all(isinstance(v, str) and v for v in d["units"].values())


def test_units_come_from_the_field_docs():
    assert field_units(ps.PIDGains)["ki"] == "V/(m s)"
    u = field_units(AISMCGains)
    assert u["a"] == "1/s" and u["p_o"] == "rad/s" and u["K_max"] == "m/s^2" and u["mode"] == "-"


def _write(tmp_path, doc):
    p = tmp_path / "c.json"
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


def test_errors(tmp_path):
    good = json.loads(save_controller(GAINS["smc"], tmp_path / "good.json").read_text())
    with pytest.raises(DataError, match="does not exist"):
        load_controller(tmp_path / "missing.json")
    with pytest.raises(DataError, match="is a folder"):
        load_controller(tmp_path)
    with pytest.raises(DataError, match="not valid JSON"):
        load_controller(_write(tmp_path, '{"format": "piezostage-controller", "kind": '))
    with pytest.raises(DataError, match="JSON object"):
        load_controller(_write(tmp_path, "[1, 2]"))
    with pytest.raises(DataError, match="not a piezostage controller file"):
        load_controller(_write(tmp_path, {"kind": "smc"}))
    with pytest.raises(DataError, match="unknown kind 'lqg'"):
        load_controller(_write(tmp_path, {**good, "kind": "lqg"}))
    for key in ("kind", "gains", "fs"):
        with pytest.raises(DataError, match=f"no '{key}' field"):
            load_controller(_write(tmp_path, {k: v for k, v in good.items() if k != key}))
    gains = dict(good["gains"])
    del gains["K"]
    with pytest.raises(DataError, match="missing field.*K"):
        load_controller(_write(tmp_path, {**good, "gains": gains}))
    with pytest.raises(DataError, match="K must be > 0"):
        load_controller(_write(tmp_path, {**good, "gains": {**good["gains"], "K": -1.0}}))
    with pytest.raises(DataError, match="unknown SMC gain field"):
        load_controller(_write(tmp_path, {**good, "gains": {**good["gains"], "bogus": 1.0}}))
    with pytest.raises(DataError, match="disagrees"):
        load_controller(_write(tmp_path, {**good, "fs": 10e3}))
    with pytest.raises(DataError, match="format_version"):
        load_controller(_write(tmp_path, {**good, "format_version": 99}))
    with pytest.raises(ParameterError, match="needs a gain set or controller of a registered family .aismc, pid, smc, smc-pi"):
        save_controller(object(), tmp_path / "x.json")
