"""The exported C code reproduces the numba kernels (compiled with the system C compiler, loaded by ctypes).

The C is generated from the kernels' own Python source (controllers._translate); these tests compare it
with the numba kernels on stress inputs for every family and every AISMC option.

Contract: outputs agree to 1e-12 V; without tanh (switching="sat", the default) they are bit-identical.

Tolerance: 1e-12 V on outputs (and matching monitors). C and numba perform the same IEEE-754 double
operations in the same order (the export keeps the association of every expression and the build
uses -ffp-contract=off, so no fused multiply-add), so on one machine they agree to the last bit;
the margin covers libm calls that are not correctly rounded (tanh with switching="tanh") in case
numba and the C compiler resolve them to different implementations, which would then propagate
through the observers' and the adaptation's integrators at the 1e-15 relative level.

Without a C compiler these tests skip, except in CI (CI=true), where they fail (see tests/conftest.py).
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import shutil
import subprocess

import numpy as np
import pytest

import piezostage as ps
from piezostage.testing import stress_inputs
from piezostage.controllers.serialization import controller_from_gains
from piezostage.controllers.supervisor import TRIP_CAUSES, Supervisor
from piezostage.deploy import CExport, c_source, export_c, load_c
from piezostage.deploy.c_build import CFLAGS
from piezostage.errors import ParameterError

FS = 10_000.0
TOL_V = 1e-12

#: input-side play operators (radius V, weight) an identified model may carry: the controllers invert them
INPUT_PLAY = ((0.25, 0.10), (0.6, 0.08), (1.2, 0.06), (2.0, 0.04))
#: the AISMC options in full factorial (nominal law x velocity observer x adaptive law x notch) ...
AISMC_AXES = (("lqr", "fixed-time"), ("hgo", "levant"), ("plestan", "huang"), (False, True))
AISMC_NAMES = [f"aismc-{m}-{v}-{law}" + ("-notch" if n else "") for m, v, law, n in itertools.product(*AISMC_AXES)]
#: ... and the other options, each on variants where it takes effect (so that every branch of the kernel runs)
AISMC_EXTRAS = {
    ("lqr", "hgo", "huang", True): {"switching": "tanh"},
    ("fixed-time", "hgo", "plestan", False): {"hgo_method": "alpha-beta"},
    ("lqr", "hgo", "plestan", True): {"hgo_method": "alpha-beta", "layer_lag": 0.0},
    ("lqr", "levant", "plestan", True): {"anti_windup": False},  # (the stress inputs reach both limits on it)
    ("fixed-time", "levant", "huang", True): {"preview_samples": 1.0},
    ("lqr", "levant", "huang", False): {"huang_dead_zone": False, "gamma_sigma": 5.0},
    ("fixed-time", "hgo", "huang", False): {"huang_dead_zone": False},
    ("fixed-time", "hgo", "huang", True): {"lag_compensation": 0.0, "switching": "tanh"},
    ("lqr", "hgo", "plestan", False): {"k_adapt": 30.0, "k_leak": 1.0},
    ("fixed-time", "levant", "plestan", True): {"k_adapt": 0.0},
    ("lqr", "levant", "huang", True): {"k_adapt": 50.0, "k_bounds": (-0.2, 0.2)},
    ("lqr", "levant", "plestan", False): {"input_play": INPUT_PLAY},
}
OTHER_NAMES = ["pid", "pid-no-feedforward", "pid-notch", "pid-input-play", "smc", "smc-sign", "smc-pi"]


@pytest.fixture(scope="module")
def designs(twin):
    lqr = ps.design_aismc(twin, fs=FS)                       # the design a user gets (auto-tuned)
    fixed = ps.design_aismc(twin, fs=FS, mode="fixed-time", auto=False)
    out = {}
    for i, (mode, vel, law, notch) in enumerate(itertools.product(*AISMC_AXES)):
        extra = AISMC_EXTRAS.get((mode, vel, law, notch), {})
        base = lqr if mode == "lqr" else fixed
        out[AISMC_NAMES[i]] = base.replace(velocity_observer=vel, adaptive_law=law,
                                           notch_freq=2500.0 if notch else 0.0, **extra)
    pid = ps.design_pid(twin, fs=FS)
    smc = ps.design_smc(twin, fs=FS)
    out.update({"pid": pid, "pid-no-feedforward": ps.PIDGains(**{**{f: getattr(pid, f) for f in pid.__dataclass_fields__},
                                                                 "feedforward": None}),
                "pid-notch": ps.PIDGains(**{**{f: getattr(pid, f) for f in pid.__dataclass_fields__},
                                            "notch_freq": 1063.0, "notch_q": 1.5, "notch_zeta": 0.03}),
                "pid-input-play": dataclasses.replace(pid, input_play=INPUT_PLAY), "smc": smc, "smc-sign": ps.design_smc(twin, fs=FS, sign=True), "smc-pi": ps.design_smc_pi(twin, fs=FS)})
    # aliases of the designs the other tests of this module use
    out["aismc-lqr"], out["aismc-fixed-time"] = lqr, fixed
    return out


_CLOSED_LOOP_Y = {}


def _stress_inputs(twin, gains, with_derivatives: bool, seed: int = 1):
    """the conformance kit's stress inputs (kit.stress_inputs) on the y of a closed-loop run of the twin: one run
    per controller family, always of the family's first design in AISMC_NAMES + OTHER_NAMES order (so that the
    inputs do not depend on which test runs first)"""
    kind = controller_from_gains(gains).kind
    if kind not in _CLOSED_LOOP_Y:
        canonical = next(g for g in _canonical_designs(twin) if controller_from_gains(g).kind == kind)
        _CLOSED_LOOP_Y[kind] = stress_inputs(canonical, twin, fs=FS, seed=seed)[0]
    y, R = _CLOSED_LOOP_Y[kind].copy(), ps.sine_reference(50.0).sample(_CLOSED_LOOP_Y[kind].shape[0], 1.0 / FS)
    if not with_derivatives:
        R[:, 1:] = np.nan
    return y, R


def _canonical_designs(twin):
    """the first design of each family, in list order: AISMC_NAMES[0] (the auto-tuned LQR design with the HGO and
    Plestan's law) and the baselines' defaults"""
    lqr = ps.design_aismc(twin, fs=FS)
    return [lqr.replace(velocity_observer="hgo", adaptive_law="plestan", notch_freq=0.0),
            ps.design_pid(twin, fs=FS), ps.design_smc(twin, fs=FS), ps.design_smc_pi(twin, fs=FS)]


def _python_run(gains, y, R):
    ctrl = gains if hasattr(gains, "kernel") else controller_from_gains(gains)
    ctrl.reset()
    mons = tuple(ctrl.kernel.monitors)
    u = np.empty(y.shape[0])
    m = np.empty((y.shape[0], len(mons)))
    for k in range(y.shape[0]):
        u[k] = ctrl.step(y[k], R[k, 0], R[k, 1], R[k, 2])
        for j, name in enumerate(mons):
            m[k, j] = ctrl.monitor(name)
    return u, {name: m[:, j] for j, name in enumerate(mons)}, ctrl.state


def _tanh(gains) -> bool:
    return getattr(gains, "switching", "sat") == "tanh"


@pytest.mark.parametrize("design", AISMC_NAMES + OTHER_NAMES)
def test_c_matches_python_kernel(designs, twin, design, tmp_path, c_compiler):
    """every family and AISMC option: the generated C equals the numba kernel over stress inputs (NaN and inf
    samples, saturation at both limits), with the reference derivatives given and derived from samples"""
    gains = designs[design]
    ctrl = controller_from_gains(gains)
    ctrl.supervisor = Supervisor.off()  # the family's kernel alone (the offset bursts would trip the supervisor)
    c = load_c(ctrl, "ctl", build_dir=tmp_path, cc=c_compiler)
    for with_derivatives in (True, False):
        y, R = _stress_inputs(twin, gains, with_derivatives)
        u_py, mon_py, state_py = _python_run(ctrl, y, R)
        u_max = 7.5
        assert np.any(u_py == u_max) and np.any(u_py == 0.0), "the stress inputs must drive the output into both limits"
        assert np.all(np.isfinite(u_py))
        c.reset()
        u_c, mon_c = c.run(y, R[:, 0], R[:, 1], R[:, 2])
        np.testing.assert_allclose(u_c, u_py, rtol=0, atol=TOL_V)
        assert set(mon_c) == set(mon_py)
        for name in mon_py:
            np.testing.assert_allclose(mon_c[name], mon_py[name], rtol=1e-12, atol=1e-300, err_msg=name)
        np.testing.assert_allclose(c.state, state_py, rtol=1e-12, atol=1e-300)
        if not _tanh(gains):
            # without libm's tanh the two are the same IEEE operations in the same order: bit-identical here
            # (a difference below TOL_V with this failing means an expression was re-associated in the C)
            np.testing.assert_array_equal(u_c, u_py)
            np.testing.assert_array_equal(c.state, state_py)
        # per-sample calls through step() give the same; reset() gives an identical run
        c.reset()
        u_step = np.array([c.step(y[k], R[k, 0], R[k, 1] if with_derivatives else None,
                                  R[k, 2] if with_derivatives else None) for k in range(300)])
        np.testing.assert_array_equal(u_step, u_c[:300])


@pytest.mark.parametrize("design", ["aismc-lqr-hgo-plestan", "aismc-fixed-time-levant-huang-notch"] + OTHER_NAMES)
def test_c_supervisor_trips_like_python(designs, twin, design, tmp_path, c_compiler):
    """with the default supervisor (on), the stress inputs' offset bursts trip it: the C trips at the same
    sample for the same cause, and outputs (the safe ramp after the trip), controller and supervisor
    states are bit-identical to the Python step()"""
    gains = designs[design]
    ctrl = controller_from_gains(gains)
    assert ctrl.supervisor.enabled
    if design == "smc-sign":  # B2-sign chatters by design (METHOD §5): the activity check trips it at once, as it
        # should; here the trip at the offset burst is compared, so that check is off
        ctrl.supervisor = dataclasses.replace(ctrl.supervisor, activity_time=0.0)
    if ctrl.supervisor.range_time == 0:  # no nominal model, no travel: the range check needs bounds given
        assert design == "pid-no-feedforward"
        ctrl.supervisor = dataclasses.replace(ctrl.supervisor, y_min=-20e-6, y_max=100e-6, range_time=0.5e-3)
    c = load_c(ctrl, "ctl", build_dir=tmp_path, cc=c_compiler)
    y, R = _stress_inputs(twin, gains, True)
    u_py, mon_py, state_py = _python_run(ctrl, y, R)
    # the +100 um burst (the voltage jumps to a limit, the measurement leaves the range)
    assert ctrl.tripped and ctrl.trip_cause in (TRIP_CAUSES[2], TRIP_CAUSES[3])
    k_trip = int(round(ctrl.trip_time * FS))
    assert 1000 <= k_trip < 1120, k_trip
    # after the trip: a ramp to u_rest at the bounded rate, then rest
    du = np.abs(np.diff(u_py[k_trip:]))
    assert du.max() <= ctrl.supervisor.ramp_rate / FS * (1 + 1e-12) and u_py[-1] == ctrl.supervisor.u_rest
    c.reset()
    assert not c.tripped
    u_c, mon_c = c.run(y, R[:, 0], R[:, 1], R[:, 2])
    assert c.tripped and c.trip_time == ctrl.trip_time
    np.testing.assert_array_equal(u_c, u_py)
    np.testing.assert_array_equal(c.state, state_py)
    np.testing.assert_array_equal(c.supervisor_state, ctrl._w)
    c.reset()
    assert not c.tripped and np.isnan(c.trip_time)


@pytest.mark.parametrize("action", ["integral", "hold"])
def test_c_pinned_trip_and_safe_actions_like_python(designs, action, tmp_path, c_compiler):
    """a PID with its gains' sign flipped pins its output at u_min while the reference is 20 um above: the C trips
    at the same sample for the pinned-output cause, and the safe action after it (the integral loop to the safe
    position, its steps rate-limited; or hold) is bit-identical to the Python step()"""
    pid = designs["pid"]
    ctrl = controller_from_gains(dataclasses.replace(pid, kp=-pid.kp, ki=-pid.ki, kd=-pid.kd))
    ctrl.supervisor = dataclasses.replace(ctrl.supervisor, action=action)
    n = 3000
    t = np.arange(n) / FS
    y = np.where(t < 0.05, 0.0, 30e-6 + 5e-6 * np.sin(2 * np.pi * 40 * t))  # later: a moving measurement
    y[2000] = np.nan  # the integral action holds on a non-finite measurement
    R = np.zeros((n, 3))
    R[:, 0] = 20e-6
    u_py, _, state_py = _python_run(ctrl, y, R)
    assert ctrl.trip_cause == TRIP_CAUSES[5]
    k = int(round(ctrl.trip_time * FS))
    assert 0 < k <= 0.005 * FS
    if action == "integral":
        assert np.ptp(u_py[k:]) > 0.5 and np.abs(np.diff(u_py[k:])).max() <= ctrl.supervisor.ramp_rate / FS * (1 + 1e-12)
    else:
        assert np.all(u_py[k:] == u_py[k - 1])
    c = load_c(ctrl, "ctl", build_dir=tmp_path, cc=c_compiler)
    u_c, _ = c.run(y, R[:, 0], R[:, 1], R[:, 2])
    assert c.tripped and c.trip_time == ctrl.trip_time
    np.testing.assert_array_equal(u_c, u_py)
    np.testing.assert_array_equal(c.state, state_py)
    np.testing.assert_array_equal(c.supervisor_state, ctrl._w)


def test_the_matrix_covers_every_option(designs):
    """the variants above run every AISMC option value, every family and both PID and SMC variants"""
    g = [designs[n] for n in AISMC_NAMES]
    for field, values in (("mode", {"lqr", "fixed-time"}), ("velocity_observer", {"hgo", "levant"}),
                          ("adaptive_law", {"plestan", "huang"}), ("switching", {"sat", "tanh"}),
                          ("hgo_method", {"euler", "alpha-beta"}), ("anti_windup", {True, False}),
                          ("huang_dead_zone", {True, False})):
        assert {getattr(x, field) for x in g} == values, field
    assert any(x.notch_freq > 0 for x in g) and any(x.notch_freq == 0 for x in g)
    assert any(x.preview_samples > 0 for x in g)
    assert any(x.lag_compensation == 0 for x in g) and any(x.lag_compensation > 0 for x in g)
    assert any(x.layer_lag == 0 for x in g) and any(x.layer_lag > 0 for x in g)
    assert any(x.k_adapt == 0 for x in g) and any(x.k_adapt > 0 and x.k_leak > 0 for x in g)
    assert any(x.mode == "fixed-time" and x.velocity_observer == "levant" and x.notch_freq > 0 for x in g)
    assert any(x.velocity_observer == "hgo" and x.hgo_method == "alpha-beta" for x in g)
    assert any(x.adaptive_law == "huang" and not x.huang_dead_zone for x in g)
    assert any(x.adaptive_law == "huang" and x.gamma_sigma > 0 for x in g)
    assert any(x.input_play for x in g) and designs["pid-input-play"].input_play
    assert designs["smc-sign"].sign and designs["pid-no-feedforward"].feedforward is None
    from piezostage.controllers import registry

    exported = {registry.family_of(designs[n]).name for n in AISMC_NAMES + OTHER_NAMES}
    assert exported == set(registry.builtin_names())


def test_safe_action_and_counter(designs, tmp_path, c_compiler):
    """a non-finite first sample returns u_safe and leaves the state (and the sample counter) untouched"""
    gains = designs["aismc-fixed-time"]
    c = load_c(gains, "ctl", build_dir=tmp_path, cc=c_compiler)
    s0 = c.state
    assert c.step(float("nan"), 10e-6) == gains.u_safe
    np.testing.assert_array_equal(c.state, s0)
    c.step(1e-6, 10e-6)
    ctrl = controller_from_gains(gains)
    ctrl.step(float("nan"), 10e-6)
    ctrl.step(1e-6, 10e-6)
    np.testing.assert_array_equal(c.state, ctrl.state)
    assert c.monitor("K_hat") == ctrl.monitor("K_hat")


def test_export_is_self_contained(designs, tmp_path):
    for kind in ("aismc-lqr", "pid", "smc-pi"):
        ex = export_c(designs[kind], tmp_path / kind, name="piezo_ctrl")
        assert isinstance(ex, CExport) and ex.header.is_file() and ex.source.is_file()
        h, c = ex.header.read_text(), ex.source.read_text()
        code = re.sub(r"/\*.*?\*/", "", h + c, flags=re.S)
        assert re.findall(r"#include\s*[<\"]([^>\"]+)", code) == ["math.h", "piezo_ctrl.h"]
        for banned in ("malloc", "calloc", "realloc", "free(", "printf", "memcpy", "float ", "static double"):
            assert banned not in code, banned
        assert "static const double PIEZO_CTRL_PARAMS" in c
        assert "double piezo_ctrl_step(piezo_ctrl_state *st, double y_m, double r_m, double r_dot, double r_ddot);" in h
        assert "[m/s^2]" in h and "NAN = not given" in h
    hdr = (tmp_path / "aismc-lqr" / "piezo_ctrl.h").read_text()
    assert "kind = aismc" in hdr and "f_n = " in hdr and "[Hz]" in hdr and "model.m = " in hdr


def test_parameters_are_exact(designs):
    """the baked-in literals parse back to the packed parameters bit for bit"""
    gains = designs["aismc-fixed-time"]
    _, c = c_source(gains, "x")
    body = c.split("X_PARAMS[X_N_PARAMS] = {", 1)[1].split("};", 1)[0]
    vals = np.array([float(v) for v in body.replace("\n", " ").split(",")])
    np.testing.assert_array_equal(vals, controller_from_gains(gains).kernel.params)


def test_compiles_warning_free_with_strict_flags(designs, tmp_path, c_compiler):
    strict = [*CFLAGS, "-Wpedantic", "-Wshadow", "-Wconversion", "-Wdouble-promotion", "-Wstrict-prototypes",
              "-Wmissing-prototypes", "-Wcast-qual", "-Wundef"]
    for kind in ("aismc-lqr", "pid", "smc", "smc-pi"):  # the C code of a family is one for all its designs
        folder = tmp_path / kind
        export_c(designs[kind], folder, name="piezo_ctrl")
        obj = folder / "piezo_ctrl.o"
        proc = subprocess.run([c_compiler, *strict, "-c", str(folder / "piezo_ctrl.c"), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0 and proc.stderr == "", (kind, proc.stderr)
        nm = shutil.which("nm")
        if nm:  # only libm may be called: no malloc, no stdio
            undef = set(subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True).stdout.split()) - {"U", "w"}
            assert undef <= {"tanh", "sqrt", "fabs", "isnan", "__isnan", "__finite"}, undef


def test_bad_kind_and_name(tmp_path):
    with pytest.raises(ParameterError, match="open-loop"):
        export_c(ps.OpenLoop(1e-4), tmp_path)
    with pytest.raises(ParameterError, match="name must be a C identifier"):
        export_c(ps.design_smc(ps.digital_twin(), fs=FS), tmp_path, name="2bad")
    with pytest.raises(ParameterError, match="C keyword"):
        c_source(ps.design_smc(ps.digital_twin(), fs=FS), name="double")
