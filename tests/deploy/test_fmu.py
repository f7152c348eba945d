"""FMI 2.0 co-simulation FMUs of the controllers and of the plant, checked by FMPy, an independent FMI importer:
its validation passes; driven through FMPy's FMI binding the controller FMU's output equals ``Controller.step()``
bit for bit over the conformance kit's stress inputs at 10 and 20 kHz (the family's kernel alone; with the
supervisor, which trips on them; with the repetitive stage); the controller FMU in closed loop with the twin
FMU gives ``ps.simulate``'s trajectory bit for bit with the noise off, and its statistics with it on; on the
study's multi-frequency experiment it gives the study's RMS error.

Without a C compiler these tests skip, except in CI (CI=true), where they fail (tests/conftest.py).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

import piezostage as ps
from piezostage import tuning
from piezostage.testing import stress_inputs
from piezostage.controllers import registry
from piezostage.controllers.serialization import controller_from_gains
from piezostage.controllers.repetitive import with_repetitive
from piezostage.controllers.supervisor import TRIP_CAUSES, Supervisor
from piezostage.deploy import DeployError
from piezostage.deploy.fmu import (FMUSlave, cosimulate, export_controller_fmu, export_plant_fmu, plant_stage,
                                   run_controller_fmu, validate_fmu)
from piezostage.deploy.fmu._package import is_unit

FAMILIES = registry.builtin_names()


def _design(name, twin, fs):
    fam = tuning.family(name)
    return fam.design_gains(twin, fs=fs, **({"auto": False} if fam.accepts("auto") else {}))


@pytest.fixture(scope="module")
def exports(twin, tmp_path_factory, c_compiler):
    """one controller FMU per family and rate, with its gain set"""
    out = {}
    folder = tmp_path_factory.mktemp("fmu")
    for fs in (10_000.0, 20_000.0):
        for name in FAMILIES:
            gains = _design(name, twin, fs)
            out[name, fs] = gains, export_controller_fmu(_unsupervised(gains), folder / f"{name}-{fs:g}.fmu",
                                                         cc=c_compiler)
    return out


def _unsupervised(gains):
    """the family's kernel alone: the stress inputs' offset bursts would trip the supervisor (its C is
    checked through a trip in test_c_export.py)"""
    ctrl = controller_from_gains(gains)
    ctrl.supervisor = Supervisor.off()
    return ctrl


def _python_run(gains, y, R):
    ctrl = _unsupervised(gains)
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


_CODE = {cause: code for code, cause in TRIP_CAUSES.items()}


def _run_with_trip_outputs(path, y, R):
    """(u, trip_cause, trip_time) after each step of the controller FMU through FMPy"""
    with FMUSlave(path) as s:
        vin, vout, vcause = s.vr(["y", "r", "r_dot", "r_ddot"]), s.vr(["u", "supervisor.trip_time"]), \
            s.vr(["supervisor.trip_cause"])
        assert s.get("supervisor.trip_cause") == 0 and math.isnan(s.get("supervisor.trip_time"))
        out, cause = np.empty((y.shape[0], 2)), np.empty(y.shape[0], dtype=int)
        for k in range(y.shape[0]):
            s.fmu.setReal(vin, [float(y[k]), float(R[k, 0]), float(R[k, 1]), float(R[k, 2])])
            s.do_step()
            out[k] = s.fmu.getReal(vout)
            cause[k] = s.fmu.getInteger(vcause)[0]
        # fmi2Reset + initialisation = Controller.reset(): the trip is cleared, the run starts over
        s.reset()
        assert s.get("supervisor.trip_cause") == 0 and math.isnan(s.get("supervisor.trip_time"))
        again = []
        for k in range(y.shape[0]):
            s.fmu.setReal(vin, [float(y[k]), float(R[k, 0]), float(R[k, 1]), float(R[k, 2])])
            s.do_step()
            again.append(s.fmu.getReal(vout)[0])
    np.testing.assert_array_equal(np.array(again), out[:, 0])
    return out[:, 0], cause, out[:, 1]


@pytest.fixture(scope="module")
def supervised(twin, tmp_path_factory, c_compiler):
    """one controller FMU per family and rate with the family's default supervisor (what 'piezostage design'
    writes and 'export-fmu' exports)"""
    folder = tmp_path_factory.mktemp("fmu-supervised")
    out = {}
    for fs in (10_000.0, 20_000.0):
        for name in FAMILIES:
            ctrl = controller_from_gains(_design(name, twin, fs))
            assert ctrl.supervisor.enabled and ctrl.supervisor.range_time > 0
            out[name, fs] = ctrl, export_controller_fmu(ctrl, folder / f"{name}-{fs:g}.fmu", cc=c_compiler)
    return out


@pytest.mark.parametrize("fs", [10_000.0, 20_000.0])
@pytest.mark.parametrize("name", FAMILIES)
def test_supervised_fmu_trips_like_controller_step(supervised, twin, name, fs):
    """the FMU carries the supervisor: on the stress inputs' +100 um burst it trips at the sample and for the
    cause of Controller.step(); u (the safe ramp after the trip) and the trip outputs equal it bit for bit at
    every step; fmi2Reset clears the trip as Controller.reset() does"""
    ctrl, ex = supervised[name, fs]
    assert validate_fmu(ex.path) == []
    y, R = stress_inputs(ctrl.gains, twin, fs=fs)
    ctrl.reset()
    u_py, cause_py, time_py = np.empty(y.shape[0]), np.empty(y.shape[0], dtype=int), np.empty(y.shape[0])
    for k in range(y.shape[0]):
        u_py[k] = ctrl.step(y[k], R[k, 0], R[k, 1], R[k, 2])
        cause_py[k], time_py[k] = _CODE[ctrl.trip_cause], ctrl.trip_time
    assert ctrl.tripped and ctrl.trip_cause in (TRIP_CAUSES[2], TRIP_CAUSES[3])
    k_trip = int(round(ctrl.trip_time * fs))
    assert 0.4 * y.shape[0] <= k_trip < 0.45 * y.shape[0], k_trip  # at the +100 um burst
    assert u_py[-1] == ctrl.supervisor.u_rest  # the safe ramp ended at rest
    u_fmu, cause_fmu, time_fmu = _run_with_trip_outputs(ex.path, y, R)
    np.testing.assert_array_equal(u_fmu, u_py)
    np.testing.assert_array_equal(cause_fmu, cause_py)
    np.testing.assert_array_equal(time_fmu, time_py)  # NaN before the trip, k_trip / fs after it
    ctrl.reset()
    assert not ctrl.tripped and math.isnan(ctrl.trip_time)
    with FMUSlave(ex.path) as s:  # its settings are read-only parameters
        assert s.get("supervisor.enabled") and s.get("supervisor.error_bound") == ctrl.supervisor.error_bound
        assert s.get("supervisor.range_time") == ctrl.supervisor.range_time and s.get("repetitive.enabled") == 0
        assert s.get("supervisor.action") == ctrl.supervisor.action.encode()


@pytest.mark.parametrize("fs", [10_000.0, 20_000.0])
@pytest.mark.parametrize("name", FAMILIES)
def test_repetitive_stage_fmu_is_bit_identical(exports, twin, name, fs, tmp_path, c_compiler):
    """the FMU carries the repetitive stage: over the stress inputs (ten periods of the 50 Hz sine) its u and
    monitors equal Controller.step() bit for bit, with the reference derivatives given and not; the stage learned
    (u differs from the FMU without it); its settings are read-only parameters"""
    gains, plain = exports[name, fs]
    ctrl = with_repetitive(gains, 0.02, cutoff=1000.0, lead=5, sensor_bandwidth=10e3)
    ctrl.supervisor = Supervisor.off()  # the stress inputs' offset bursts would trip it (tested above)
    ex = export_controller_fmu(ctrl, tmp_path / "rc.fmu", cc=c_compiler)
    assert validate_fmu(ex.path) == []
    y, R = stress_inputs(gains, twin, fs=fs, duration=0.2)
    for with_derivatives in (True, False):
        Rk = R.copy()
        if not with_derivatives:
            Rk[:, 1:] = np.nan
        ctrl.reset()
        mons = tuple(ctrl.kernel.monitors)
        u_py, m_py = np.empty(y.shape[0]), np.empty((y.shape[0], len(mons)))
        for k in range(y.shape[0]):
            u_py[k] = ctrl.step(y[k], Rk[k, 0], Rk[k, 1], Rk[k, 2])
            m_py[k] = [ctrl.monitor(n) for n in mons]
        assert np.any(ctrl._m != 0.0), "the stage learned"
        u_fmu, mon_fmu = run_controller_fmu(ex.path, y, Rk[:, 0], Rk[:, 1], Rk[:, 2])
        np.testing.assert_array_equal(u_fmu, u_py)
        for j, m in enumerate(mons):
            np.testing.assert_array_equal(mon_fmu[m], m_py[:, j], err_msg=m)
        u_plain, _ = run_controller_fmu(plain.path, y, Rk[:, 0], Rk[:, 1], Rk[:, 2], monitors=False)
        assert not np.array_equal(u_plain, u_fmu)
    with FMUSlave(ex.path) as s:
        assert s.get("repetitive.enabled") and s.get("repetitive.period") == 0.02 and s.get("repetitive.lead") == 5
        assert s.get("repetitive.sensor_bandwidth") == 10e3 and not s.get("supervisor.enabled")


@pytest.mark.parametrize("name", ["aismc", "pid"])
def test_input_play_inverse_fmu_is_bit_identical(exports, twin, name, tmp_path, c_compiler):
    """a design for a model with input-side plays (the law inverts them): the FMU's u and monitors equal
    Controller.step() bit for bit over the stress inputs; the plays are read-only parameters design.input_play[i,j]"""
    import dataclasses

    gains, plain = exports[name, 10_000.0]
    play = ((0.2, 0.15), (0.7, 0.1))
    g = dataclasses.replace(gains, input_play=play)
    ex = export_controller_fmu(_unsupervised(g), tmp_path / "play.fmu", cc=c_compiler)
    assert validate_fmu(ex.path) == []
    y, R = stress_inputs(gains, twin, fs=10_000.0)
    u_py, mon_py = _python_run(g, y, R)
    u_fmu, mon_fmu = run_controller_fmu(ex.path, y, R[:, 0], R[:, 1], R[:, 2])
    np.testing.assert_array_equal(u_fmu, u_py)
    for m in mon_py:
        np.testing.assert_array_equal(mon_fmu[m], mon_py[m], err_msg=m)
    assert not np.array_equal(u_fmu, run_controller_fmu(plain.path, y, R[:, 0], R[:, 1], R[:, 2], monitors=False)[0])
    with FMUSlave(ex.path) as s:
        got = [[s.get(f"design.input_play[{i},{j}]") for j in (1, 2)] for i in (1, 2)]
        assert got == [list(r) for r in play] and "radius [V]" in s.vars["design.input_play[1,1]"].description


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
    assert var["supervisor.trip_cause"].get("causality") == "output" and var["supervisor.trip_cause"][0].tag == "Integer"
    assert var["supervisor.trip_time"].get("causality") == "output" and var["supervisor.trip_time"][0].get("unit") == "s"
    for n in ("supervisor.error_bound", "supervisor.range_time", "repetitive.enabled"):
        assert var[n].get("causality") == "calculatedParameter" and var[n].get("description"), n
    assert var["supervisor.range_time"][0].get("unit") == "s"  # its doc's first bracket is "[y_min, y_max]"
    units = {u.get("name"): u for u in root.find("UnitDefinitions")}
    assert units["V"].find("BaseUnit").attrib == {"kg": "1", "m": "2", "s": "-3", "A": "-1"}
    assert all(is_unit(u) for u in units), sorted(units)  # units, not bracketed remarks of a docstring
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


def test_no_compiler_is_a_clear_error(exports, tmp_path, monkeypatch, capsys):
    """a compiler given that does not exist, and none at all ($CC pointing at nothing, nothing on PATH): a
    DeployError naming what was tried, nothing written; the CLI exits 2 with that line, no traceback"""
    from piezostage.cli import main

    gains, _ = exports["pid", 10_000.0]
    with pytest.raises(DeployError, match="no C compiler found"):
        export_controller_fmu(gains, tmp_path / "pid.fmu", cc="no-such-compiler-xyz")
    empty = tmp_path / "empty-path"
    empty.mkdir()
    monkeypatch.setenv("CC", str(tmp_path / "nothing" / "cc"))
    monkeypatch.setenv("PATH", str(empty))
    for export in (lambda out: export_controller_fmu(gains, out), lambda out: export_plant_fmu("twin", out)):
        with pytest.raises(DeployError, match=r"no C compiler found \(tried None and \$CC, cc, gcc, clang on PATH\)"):
            export(tmp_path / "x.fmu")
    ctrl = tmp_path / "pid.json"
    ps.save_controller(gains, ctrl)
    for source in (str(ctrl), "twin"):
        assert main(["export-fmu", source, "--out", str(tmp_path / "x.fmu")]) == 2
        err = capsys.readouterr().err
        assert "no C compiler found" in err and "Traceback" not in err
    assert not list(tmp_path.glob("*.fmu")) and not list(tmp_path.glob(".*.part"))


def _rebuilt_by_fmpy(path, folder):
    """the FMU ``path`` with its binary deleted and rebuilt from its ``sources/`` alone by FMPy's own build
    (fmpy.build: CMake and the system compiler), as an importer on another platform would"""
    import shutil

    from fmpy.build import build_platform_binary

    unz = folder / (path.stem + "-unzipped")
    with zipfile.ZipFile(path) as z:
        z.extractall(unz)
    for lib in (unz / "binaries").rglob("*.*"):
        lib.unlink()
    build = folder / (path.stem + "-build")
    build.mkdir()
    build_platform_binary(unz.resolve(), build_dir=build.resolve())
    assert list((unz / "binaries").rglob("*.*")), "FMPy built no binary"
    out = folder / (path.stem + "-rebuilt.fmu")
    shutil.make_archive(str(out.with_suffix("")), "zip", unz)
    out.with_suffix(".zip").rename(out)
    return out


def test_sources_rebuild_the_fmus(supervised, plants, twin, tmp_path, cmake):
    """the sources in the archive are complete: FMPy's build (CMake, its own build script, not ours) rebuilds the
    controller and the plant FMU from them; the rebuilt pair computes what the shipped binaries compute (bit for
    bit on x86-64, whose baseline has no fused multiply-add for the compiler to contract into)"""
    import platform

    ctrl, ex = supervised["aismc", 10_000.0]
    c2, p2 = _rebuilt_by_fmpy(ex.path, tmp_path), _rebuilt_by_fmpy(plants[10_000.0].path, tmp_path)
    assert validate_fmu(c2) == [] and validate_fmu(p2) == []
    y, R = stress_inputs(ctrl.gains, twin, fs=10_000.0)
    u0, mon0 = run_controller_fmu(ex.path, y, R[:, 0], R[:, 1], R[:, 2])
    u1, mon1 = run_controller_fmu(c2, y, R[:, 0], R[:, 1], R[:, 2])
    ref = ps.multi_reference()
    a = cosimulate(ex.path, plants[10_000.0].path, ref, duration=0.05, plant_parameters={"noise_rms": 0.0})
    b = cosimulate(c2, p2, ref, duration=0.05, plant_parameters={"noise_rms": 0.0})
    if platform.machine().lower() in ("x86_64", "amd64"):
        np.testing.assert_array_equal(u1, u0)
        for m in mon0:
            np.testing.assert_array_equal(mon1[m], mon0[m], err_msg=m)
        np.testing.assert_array_equal(b.x, a.x)
        np.testing.assert_array_equal(b.y, a.y)
    else:  # a compiler may contract a*b+c there: the last bits may differ
        np.testing.assert_allclose(u1, u0, rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)
    assert np.ptp(a.x) > 1e-6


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
    # the FMU of a controller file is the controller of the file: its supervisor and its repetitive stage
    smc = ps.load_controller(ctrl)
    smc.supervisor = Supervisor(error_bound=25e-6, action="hold")
    smc.repetitive = ps.RepetitiveParams(period=0.02, lead=4)
    ps.save_controller(smc, ctrl)
    assert main(["export-fmu", str(ctrl), "--out", str(out)]) == 0
    capsys.readouterr()
    with FMUSlave(out) as s:
        assert s.get("supervisor.error_bound") == 25e-6 and s.get("supervisor.action") == b"hold"
        assert s.get("repetitive.enabled") and s.get("repetitive.period") == 0.02 and s.get("repetitive.lead") == 4
    y, R = stress_inputs(smc.gains, ps.digital_twin(), fs=10_000.0, duration=0.1)
    smc.reset()
    u_py = np.array([smc.step(y[k], R[k, 0], R[k, 1], R[k, 2]) for k in range(y.shape[0])])
    assert smc.tripped  # the hold action after the trip, as in the file
    np.testing.assert_array_equal(run_controller_fmu(out, y, R[:, 0], R[:, 1], R[:, 2], monitors=False)[0], u_py)
    for args, message in ((["missing.json", "--out", "a.fmu"], "does not exist"),
                          ([str(ctrl), "--out", "a.zip"], "--out must name a .fmu"),
                          ([str(ctrl), "--out", "a.fmu", "--name", "9x"], "C identifier")):
        assert main(["export-fmu", *args]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err


# ------------------------------------------------------------------------------------------------
# the plant FMU, and the two in closed loop driven by FMPy
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def plants(twin, tmp_path_factory, c_compiler):
    folder = tmp_path_factory.mktemp("plant")
    return {fs: export_plant_fmu("twin", folder / f"stage-{fs:g}.fmu", fs=fs, cc=c_compiler)
            for fs in (10_000.0, 20_000.0)}


def _quiet(twin):
    return twin.replace(realism=twin.realism.replace(noise_rms=0.0))


@pytest.mark.parametrize("fs", [10_000.0, 20_000.0])
@pytest.mark.parametrize("name", ["aismc", "pid"])
def test_closed_loop_of_two_fmus_is_simulate_bit_for_bit(exports, plants, twin, name, fs):
    """controller FMU + twin FMU (full realism: delay, DAC/ADC, amplifier and sensor lags, second mode), driven by
    FMPy, on the multi-frequency reference with the noise off: the trajectory of ps.simulate, bit for bit"""
    gains, ctrl = exports[name, fs]
    assert validate_fmu(plants[fs].path) == []
    ref = ps.multi_reference()
    res = cosimulate(ctrl.path, plants[fs].path, ref, duration=0.1, plant_parameters={"noise_rms": 0.0})
    sim = ps.simulate(_quiet(twin), duration=0.1, fs=fs, controller=controller_from_gains(gains), reference=ref)
    np.testing.assert_array_equal(res.y, sim.y[:, 0])
    np.testing.assert_array_equal(res.x, sim.x[:, 0])
    np.testing.assert_array_equal(res.u_dac, sim.u[:, 0])
    assert np.ptp(res.x) > 5e-6  # it tracks: the comparison is not of two resting plants


def test_noise_has_the_statistics_of_simulate(exports, plants, twin):
    """noise on: the FMU's own generator (seeded) gives the sensor-noise RMS and the tracking RMS error of simulate"""
    gains, ctrl = exports["aismc", 10_000.0]
    ref = ps.multi_reference()
    rms = lambda e: float(np.sqrt(np.mean(e[e.shape[0] // 2:] ** 2)))  # noqa: E731
    a = cosimulate(ctrl.path, plants[10_000.0].path, ref, duration=0.3, plant_parameters={"seed": 3})
    b = cosimulate(ctrl.path, plants[10_000.0].path, ref, duration=0.3, plant_parameters={"seed": 4})
    quiet = cosimulate(ctrl.path, plants[10_000.0].path, ref, duration=0.3, plant_parameters={"noise_rms": 0.0})
    sim = ps.simulate(twin, duration=0.3, fs=10_000.0, controller=controller_from_gains(gains), reference=ref, seed=3)
    assert not np.array_equal(a.y, b.y)
    # measured minus the noise-free measurement of the same run is noise + ADC rounding (open loop would be exact;
    # in closed loop the noise also moves the plant, by far less than the noise itself)
    lsb = twin.realism.adc_range / 2 ** twin.realism.adc_bits
    expected = math.hypot(twin.realism.noise_rms, lsb / math.sqrt(12))
    with FMUSlave(plants[10_000.0].path, parameters={"seed": 3}) as p:
        ys = []
        for _ in range(4000):
            p.set("u", 3.0)
            p.do_step()
            ys.append((p.get("y"), p.get("state.ys")))
    d = np.diff(np.array(ys), axis=1)[2000:, 0]
    assert abs(np.std(d) / expected - 1) < 0.06 and abs(np.mean(d)) < 0.1e-9
    e_fmu, e_sim, e_quiet = rms(a.y - a.r), rms(sim.y[:, 0] - sim.r[:, 0]), rms(quiet.y - quiet.r)
    assert e_fmu != e_quiet
    assert abs(e_fmu / e_sim - 1) < 0.05, (e_fmu, e_sim)


@pytest.fixture(scope="module")
def study_multi():
    """the study's multi-frequency experiment (the suite's headline: axis x, its duration, window, seed, realism and
    coupling proxy, at the suite's rate and substeps), every controller of it designed for the twin"""
    from piezostage.experiments import runner
    from piezostage.experiments.config import load_config

    config = load_config()
    exp = runner._reference_experiment(config)
    assert exp is not None and exp.reference.kind == "multi" and exp.axes == ("x",)
    twin = ps.digital_twin()
    gains = {runner._design_key(n, exp, "x"): _design(n, twin, config.fs) for n in exp.controllers}
    return config, exp, gains


@pytest.mark.parametrize("noise", [False, True])
def test_study_multi_experiment_through_fmus_gives_the_study_rms_error(study_multi, tmp_path, c_compiler, noise):
    """the study's multi-frequency experiment run by FMPy on the controller FMU (its supervisor on) + the plant FMU
    (the coupling proxy's force into f_ext) gives the RMS error the study records (run_experiment): every metric
    equal with the noise off, the RMS errors within 1 % with it on (the FMU's own noise draws)"""
    from piezostage.experiments import runner
    from piezostage.simulation.metrics import tracking_metrics

    config, exp, gains = study_multi
    if not noise:
        exp = exp.model_copy(update={"realism": {**exp.realism, "noise_rms": 0.0}})
    records = {r["controller"]: r for r in runner.run_experiment(config, exp, gains, None, figures=False).records}
    stage = config.stage(exp.realism)
    assert (stage.realism.noise_rms > 0) == noise
    force, proxied = runner.coupling_proxy(config, exp, stage)
    assert proxied == {"x": ["y"]}
    plant = export_plant_fmu(stage, tmp_path / "plant.fmu", fs=config.fs, substeps=config.substeps, seed=exp.seed,
                             cc=c_compiler)
    p = stage.true_params("x")
    n = int(round(exp.duration * config.fs))
    with pytest.raises(DeployError, match=rf"external_force must be \({n},\) finite values"):
        cosimulate(export_controller_fmu(gains[next(iter(gains))], tmp_path / "c.fmu", cc=c_compiler).path,
                   plant.path, exp.signals()["x"], duration=exp.duration, external_force=force[:10, 0])
    for name in exp.controllers:
        rec = records[name]
        ctrl = controller_from_gains(gains[runner._design_key(name, exp, "x")])
        fmu = export_controller_fmu(ctrl, tmp_path / f"{name}.fmu", cc=c_compiler)
        res = cosimulate(fmu.path, plant.path, exp.signals()["x"], duration=exp.duration, external_force=force[:, 0])
        m = tracking_metrics(res.t, res.r, res.x, res.y, res.u_dac, t_start=exp.t_window, u_min=p.u_min,
                             u_max=p.u_max, t_control=stage.realism.delay_samples / config.fs)
        assert rec["status"] == "ok" and not rec["tripped"], name
        if noise:
            for key in ("e_rms_permille", "e_rms_permille_measured"):
                assert abs(m[key] / rec[key] - 1) < 0.01, (name, key, m[key], rec[key])
        else:
            m = {k: v for k, v in m.items() if not k.startswith("k_hat")}  # (cosimulate records no monitors)
            assert m == {k: rec[k] for k in m} and len(m) >= 15, name


def test_plant_parameters_and_errors(plants, twin, tmp_path, c_compiler):
    """read-only plant and realism parameters with units; seed and noise_rms settable before initialisation only;
    a bad seed or a non-finite input is an FMI error with a message; an identified stage model exports too"""
    from fmpy.fmi1 import FMICallException

    from piezostage.identification.model import IdentifiedModel

    ex = plants[10_000.0]
    with zipfile.ZipFile(ex.path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    var = {v.get("name"): v for v in root.find("ModelVariables")}
    assert var["u"].get("causality") == "input" and var["u"][0].get("unit") == "V"
    assert var["y"].get("causality") == "output" and var["x"][0].get("unit") == "m"
    assert var["seed"].get("causality") == "parameter" and var["seed"][0].tag == "Integer"
    assert var["plant.k"].get("causality") == "calculatedParameter" and var["plant.k"][0].get("unit") == "N/m"
    assert var["realism.delay_samples"][0].tag == "Integer" and "realism.mode2_freq" in var
    true = twin.true_params("x")
    with FMUSlave(ex.path) as p:
        assert p.get("plant.k") == true.k and p.get("noise_rms") == twin.realism.noise_rms
        assert p.get("realism.delay_samples") == twin.realism.delay_samples
        with pytest.raises(FMICallException):
            p.set("seed", 5)
        with pytest.raises(FMICallException):
            p.set("plant.k", 1.0)
        p.set("u", float("nan"))
        with pytest.raises(FMICallException):
            p.do_step()
    with pytest.raises(FMICallException):
        FMUSlave(ex.path, parameters={"seed": -1})
    model = IdentifiedModel(family="hfm", params=true, dynamics="full", dt=1e-4, noise_rms=1e-9)
    path = tmp_path / "MODEL.json"
    model.save(path)
    stage, _ = plant_stage(str(path))
    assert stage.realism.mismatch is None and stage.true_params("x") == true and stage.realism.noise_rms == 1e-9
    m = export_plant_fmu(str(path), tmp_path / "model.fmu", fs=10_000.0, cc=c_compiler)
    assert validate_fmu(m.path) == []
    with pytest.raises(ps.ParameterError, match="neither 'twin' nor an existing MODEL.json"):
        export_plant_fmu("nope.json", tmp_path / "x.fmu")
    with pytest.raises(ps.ParameterError, match="substeps"):
        export_plant_fmu("twin", tmp_path / "x.fmu", fs=10_000.0, substeps=1)


def test_cli_export_plant_fmu(tmp_path, capsys, c_compiler):
    from piezostage.cli import main

    out = tmp_path / "stage.fmu"
    assert main(["export-fmu", "twin", "--out", str(out), "--fs", "10000", "--axis", "y", "--seed", "7"]) == 0
    assert "inputs:  u, f_ext" in capsys.readouterr().out
    with FMUSlave(out) as p:
        assert p.get("seed") == 7 and p.get("axis") == b"y" and p.get("fs") == 10_000.0
    assert main(["export-fmu", "twin", "--out", str(out), "--axis", "w"]) == 2
    err = capsys.readouterr().err
    assert "Invalid value for '--axis': 'w' is not one of" in err and "'x', 'y', 'z'" in err


def test_plant_fmu_with_payload_contact_and_input_play_is_simulate(tmp_path, c_compiler):
    """the items of issue 10 in the plant FMU: a payload, a contact that engages and releases, input-side
    play operators; with them the slew limit (engaged) and creep; open loop on the seed's multi-frequency
    voltage, noise off: simulate bit for bit"""
    stage = ps.digital_twin(noise_rms=0.0, payload_mass=0.05, contact_stiffness=0.3, contact_position=40e-6,
                            contact_damping=100.0, input_play=((0.2, 0.15), (0.7, 0.1)), delay_samples=2,
                            slew_rate=200.0, creep_amplitude=0.05, creep_tau=(0.005, 0.05))
    fs, n = 10_000.0, 800
    ex = export_plant_fmu(stage, tmp_path / "items.fmu", fs=fs, cc=c_compiler)
    assert validate_fmu(ex.path) == []
    u = ps.paper_multi()(np.arange(n) / fs)
    sim = ps.simulate(stage, excitation=u, duration=n / fs, fs=fs)
    xs, us, creep = [], [], []
    with FMUSlave(ex.path) as p:
        for uk in u:
            xs.append(p.get("x"))
            creep.append(p.get("state.c1"))
            p.set("u", float(uk))
            p.do_step()
            us.append(p.get("u_dac"))
    xs = np.array(xs)
    np.testing.assert_array_equal(xs, sim.x[:, 0])
    np.testing.assert_array_equal(np.array(us), sim.u[:, 0])
    du = np.abs(np.diff(sim.u[:, 0]))
    assert np.count_nonzero(np.abs(du - 200.0 / fs) < 1e-12) >= 10  # the slew limit engaged
    assert np.ptp(creep) > 0  # the creep element moved
    with FMUSlave(ex.path) as p:  # the realism items read-only, the plays as rows (radius [V], weight [-])
        assert [p.get(f"realism.input_play[{i},{j}]") for i in (1, 2) for j in (1, 2)] == [0.2, 0.15, 0.7, 0.1]
        assert p.get("realism.slew_rate") == 200.0 and p.get("realism.creep_tau[1]") == 0.005
    assert np.count_nonzero(np.diff((xs > 40e-6).astype(int)) == 1) >= 1  # the contact engaged
