"""FMI 2.0 co-simulation FMUs of the controllers (and of the plant, below), checked by FMPy, an independent
FMI importer: its validation passes, and driven through FMPy's FMI binding the controller FMU's output
equals ``Controller.step()`` bit for bit over the conformance kit's stress inputs at 10 and 20 kHz.

Without a C compiler these tests skip, except in CI (CI=true), where they fail (tests/conftest.py).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

import piezostage as ps
from piezostage.testing import stress_inputs
from piezostage.controllers import registry
from piezostage.controllers.serialization import controller_from_gains
from piezostage.deploy import DeployError
from piezostage.deploy.fmu import FMUSlave, export_controller_fmu, run_controller_fmu, validate_fmu

FAMILIES = registry.builtin_names()


def _design(name, twin, fs):
    fam = registry.family(name)
    return fam.design_gains(twin, fs=fs, **({"auto": False} if fam.accepts("auto") else {}))


@pytest.fixture(scope="module")
def exports(twin, tmp_path_factory, c_compiler):
    """one controller FMU per family and rate, with its gain set"""
    out = {}
    folder = tmp_path_factory.mktemp("fmu")
    for fs in (10_000.0, 20_000.0):
        for name in FAMILIES:
            gains = _design(name, twin, fs)
            out[name, fs] = gains, export_controller_fmu(gains, folder / f"{name}-{fs:g}.fmu", cc=c_compiler)
    return out


def _python_run(gains, y, R):
    ctrl = controller_from_gains(gains)
    ctrl.reset()
    mons = tuple(ctrl.kernel.monitors)
    u = np.empty(y.shape[0])
    m = np.empty((y.shape[0], len(mons)))
    for k in range(y.shape[0]):
        u[k] = ctrl.step(y[k], R[k, 0], R[k, 1], R[k, 2])
        m[k] = [ctrl.monitor(n) for n in mons]
    return u, {n: m[:, j] for j, n in enumerate(mons)}


@pytest.mark.parametrize("fs", [10_000.0, 20_000.0])
@pytest.mark.parametrize("name", FAMILIES)
def test_controller_fmu_is_valid_and_bit_identical(exports, twin, name, fs):
    gains, ex = exports[name, fs]
    assert validate_fmu(ex.path) == []
    y, R = stress_inputs(gains, twin, fs=fs)
    for with_derivatives in (True, False):
        Rk = R.copy()
        if not with_derivatives:
            Rk[:, 1:] = np.nan
        u_py, mon_py = _python_run(gains, y, Rk)
        assert np.any(u_py == 7.5) and np.any(u_py == 0.0), "the stress inputs must drive the output into both limits"
        u_fmu, mon_fmu = run_controller_fmu(ex.path, y, Rk[:, 0], Rk[:, 1], Rk[:, 2])
        np.testing.assert_array_equal(u_fmu, u_py)
        assert set(mon_fmu) == set(mon_py) and mon_py
        for m in mon_py:
            np.testing.assert_array_equal(mon_fmu[m], mon_py[m], err_msg=m)


def test_model_description(exports):
    """fixed step 1/fs, co-simulation only, inputs / output / monitors / read-only design parameters with units and
    descriptions, sources in the archive"""
    gains, ex = exports["aismc", 10_000.0]
    with zipfile.ZipFile(ex.path) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert f"binaries/{ex.platform}/{ex.model_identifier}.so" in names
    assert {"sources/fmi2_wrapper.c", "sources/model.c", "sources/model.h", "sources/fmi2Functions.h",
            f"sources/{ex.model_identifier}_ctrl.c"} <= names
    assert root.get("fmiVersion") == "2.0" and root.find("ModelExchange") is None
    cs = root.find("CoSimulation")
    assert cs.get("canHandleVariableCommunicationStepSize") == "false"
    assert float(root.find("DefaultExperiment").get("stepSize")) == 1e-4
    files = {f.get("name") for f in cs.find("SourceFiles")}
    assert "fmi2_wrapper.c" in files and f"{ex.model_identifier}_ctrl.c" in files
    var = {v.get("name"): v for v in root.find("ModelVariables")}
    for n, unit in (("y", "m"), ("r", "m"), ("r_dot", "m/s"), ("r_ddot", "m/s^2")):
        assert var[n].get("causality") == "input" and var[n][0].get("unit") == unit
    assert var["u"].get("causality") == "output" and var["u"][0].get("unit") == "V"
    assert {"monitor.K_hat", "monitor.s"} <= set(var)
    f_n = var["design.f_n"]
    assert f_n.get("causality") == "calculatedParameter" and f_n[0].get("unit") == "Hz"
    assert "natural frequency" in f_n.get("description")
    assert var["design.model.k"][0].get("unit") == "N/m" and var["design.mode"][0].tag == "String"
    units = {u.get("name"): u for u in root.find("UnitDefinitions")}
    assert units["V"].find("BaseUnit").attrib == {"kg": "1", "m": "2", "s": "-3", "A": "-1"}
    # the design values are readable and equal the gain set's
    with FMUSlave(ex.path) as s:
        assert s.get("design.f_n") == gains.f_n and s.get("design.model.m") == gains.model.m
        assert s.get("fs") == 10_000.0 and s.get("u") == gains.u_safe
        assert s.get("monitor.K_hat") == gains.K0


def test_reset_and_read_only(exports, twin):
    """fmi2Reset + initialisation gives the run of Controller.reset(); parameters and outputs cannot be set; a
    communication step other than 1/fs is an error; an FMU state saved and restored replays the same steps"""
    from fmpy.fmi1 import FMICallException

    gains, ex = exports["aismc", 10_000.0]
    y, R = stress_inputs(gains, twin, fs=10_000.0)
    n = 300
    with FMUSlave(ex.path) as s:
        vin, vu = s.vr(["y", "r", "r_dot", "r_ddot"]), s.vr(["u"])

        def run(k0, k1):
            out = []
            for k in range(k0, k1):
                s.fmu.setReal(vin, list(map(float, (y[k], R[k, 0], R[k, 1], R[k, 2]))))
                s.do_step()
                out.append(s.fmu.getReal(vu)[0])
            return np.array(out)

        first = run(0, n)
        saved = s.fmu.getFMUstate()
        tail = run(n, 2 * n)
        s.fmu.setFMUstate(saved)
        np.testing.assert_array_equal(run(n, 2 * n), tail)
        s.fmu.freeFMUstate(saved)
        s.reset()
        np.testing.assert_array_equal(run(0, n), first)
        for name in ("design.f_n", "u", "monitor.K_hat"):
            with pytest.raises(FMICallException):
                s.set(name, 1.0)
        with pytest.raises(FMICallException):
            s.fmu.doStep(currentCommunicationPoint=s.time, communicationStepSize=2e-4)
    u_py, _ = _python_run(gains, y[:n], R[:n])
    np.testing.assert_array_equal(first, u_py)


def test_no_compiler_is_a_clear_error(exports, tmp_path):
    gains, _ = exports["pid", 10_000.0]
    with pytest.raises(DeployError, match="no C compiler found"):
        export_controller_fmu(gains, tmp_path / "pid.fmu", cc="no-such-compiler-xyz")
    assert not (tmp_path / "pid.fmu").exists()


def test_bad_arguments(exports, tmp_path):
    gains, _ = exports["pid", 10_000.0]
    with pytest.raises(ps.ParameterError, match=r"must end in \.fmu"):
        export_controller_fmu(gains, tmp_path / "pid.zip")
    with pytest.raises(ps.ParameterError, match="C identifier"):
        export_controller_fmu(gains, tmp_path / "pid.fmu", identifier="9lives")
    with pytest.raises(ps.ParameterError, match="cannot export controller kind"):
        export_controller_fmu(object(), tmp_path / "x.fmu")


def test_cli_export_fmu(tmp_path, capsys, c_compiler):
    from piezostage.cli import main

    ctrl = tmp_path / "smc.json"
    ps.save_controller(ps.design_smc(ps.digital_twin(), fs=10_000.0), ctrl)
    out = tmp_path / "smc.fmu"
    assert main(["export-fmu", str(ctrl), "--out", str(out), "--name", "stage_smc"]) == 0
    text = capsys.readouterr().out
    assert "wrote" in text and "stage_smc" in text and "inputs:  y, r, r_dot, r_ddot" in text
    assert validate_fmu(out) == []
    for args, message in ((["missing.json", "--out", "a.fmu"], "does not exist"),
                          ([str(ctrl), "--out", "a.zip"], "--out must name a .fmu"),
                          ([str(ctrl), "--out", "a.fmu", "--name", "9x"], "C identifier")):
        assert main(["export-fmu", *args]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
