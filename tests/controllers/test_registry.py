"""One registered record per controller family, and everything derives from it.

The test family below ("iff-test": integral control plus the static model feedforward) is one module's
worth of code (gains, controller, kernel, layouts, design function) and one registration; it is then
found by the design command, the sweep designer, simulate (through the uncached loop), controller
files, the C export (bit-identical) and the study runner's report, none of which names it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numba as nb
import numpy as np
import pytest

import piezostage as ps
from piezostage.cli import main
from piezostage.controllers import registry
from piezostage.controllers._common import clip
from piezostage.controllers._dispatch_gen import render_dispatch, render_lanes
from piezostage.controllers.base import KernelBundle, KernelController
from piezostage.controllers.layout import Layout
from piezostage.controllers.supervisor import Supervisor
from piezostage.errors import ParameterError

# ------------------------------------------------------------------------------------------------
# the extra family: one module's worth of code ...
# ------------------------------------------------------------------------------------------------
PARAMS = Layout("DT KI K P1 P3 P5 GU UMIN UMAX USAFE", c_prefix="P_", bind=globals())
STATE = Layout("I UP SAT", c_prefix="S_", bind=globals())
MONITORS = {"integral": _I}


@nb.njit(cache=False)
def iff_step(p, s, y, r, r_dot, r_ddot):
    """integral control with the static model feedforward (k r + Psi(r)) / g_u"""
    if not (math.isfinite(y) and math.isfinite(r)):
        return s[_UP]
    e = r - y
    sat = s[_SAT]
    if not ((sat > 0.0 and e > 0.0) or (sat < 0.0 and e < 0.0)):  # conditional integration
        s[_I] += p[_DT] * e
    r2 = r * r
    u = (p[_K] * r + r * (p[_P1] + r2 * (p[_P3] + r2 * p[_P5]))) / p[_GU] + p[_KI] * s[_I]
    us = clip(u, p[_UMIN], p[_UMAX])
    s[_SAT] = 1.0 if u > p[_UMAX] else (-1.0 if u < p[_UMIN] else 0.0)
    s[_UP] = us
    return us


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class IFFGains:
    fs: float
    """sampling rate [Hz]"""
    ki: float
    """integral gain [V/(m s)]"""
    model: ps.StageParams
    """nominal model of the feedforward"""

    def to_dict(self) -> dict:
        return {"fs": self.fs, "ki": self.ki, "model": self.model.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> "IFFGains":
        unknown = sorted(set(d) - {"fs", "ki", "model"})
        if unknown:
            raise ParameterError(f"unknown IFF gain field(s) {unknown}")
        return cls(fs=d["fs"], ki=d["ki"], model=ps.StageParams.from_dict(d["model"]))

    def pack(self) -> np.ndarray:
        m = self.model
        p = np.zeros(PARAMS.size)
        p[_DT], p[_KI], p[_K], p[_GU] = 1.0 / self.fs, self.ki, m.k, m.g_u
        p[_P1], p[_P3], p[_P5] = m.psi
        p[_UMIN], p[_UMAX], p[_USAFE] = m.u_min, m.u_max, m.u_min
        return p


class IFF(KernelController):
    def __init__(self, gains: IFFGains):
        self.gains = gains
        s0 = np.zeros(STATE.size)
        s0[_UP] = gains.model.u_min
        super().__init__(KernelBundle(iff_step, gains.pack(), s0, dict(MONITORS)), 1.0 / gains.fs)


def design_iff(model, *, fs: float = 20000.0, bandwidth: float | None = None, axis: str = "x") -> IFFGains:
    """crossover ``bandwidth`` [Hz] (default 100) of the integral loop on the static gain g_u / k"""
    from piezostage.controllers.design import design_model

    p = design_model(model, fs, axis=axis).params
    fc = 100.0 if bandwidth is None else bandwidth
    return IFFGains(fs=fs, ki=2 * math.pi * fc * p.k / p.g_u, model=p)


# ... and one registration
EXTRA = registry.ControllerFamily(name="iff-test", label="I + FF (test family)", gains=IFFGains, controller=IFF,
                                  kernel=iff_step, params=PARAMS, state=STATE, monitors=MONITORS, design=design_iff,
                                  color="#17becf")

FS = 10_000.0


@pytest.fixture()
def extra():
    with registry.registered(EXTRA) as fam:
        yield fam
    assert "iff-test" not in registry.names()


# ------------------------------------------------------------------------------------------------
def test_extra_family_is_found_by_every_consumer(extra, twin, tmp_path, capsys, c_compiler):
    from piezostage.testing import check_controller

    from piezostage.controllers.serialization import KINDS, load_controller, load_gains, save_controller
    from piezostage.deploy import c_source, load_c
    from piezostage.experiments import parse_config
    from piezostage.experiments.runner import run_study
    from piezostage.tuning import Designer

    assert registry.family("iff-test") is extra and IFF.kind == "iff-test" and KINDS["iff-test"] == (IFFGains, IFF)
    assert not extra.builtin  # runs through the uncached twin of the fused loop

    # design: the CLI (no if/elif over kinds), the family's options and the sweep designer
    f = tmp_path / "iff.json"
    assert main(["design", "twin", "--family", "iff-test", "--fs", str(FS), "--bandwidth", "80", "--out", str(f)]) == 0
    out = capsys.readouterr().out
    assert "iff-test design" in out and "ki" in out
    assert main(["design", "twin", "--family", "iff-test", "--mode", "lqr", "--out", str(f)]) == 2
    assert "--mode applies to --family aismc only (got --family iff-test)" in capsys.readouterr().err
    doc = json.loads(f.read_text())
    assert doc["kind"] == "iff-test" and doc["units"]["ki"] == "V/(m s)" and doc["model"]["k"] > 0
    swept = Designer(kind="iff-test", model=twin, fs=FS)(bandwidth=50.0)
    assert isinstance(swept, IFF) and swept.gains.ki < load_gains(f).ki

    # serialisation: save / load gives the same gains, and the controller
    ctrl = load_controller(f)
    assert isinstance(ctrl, IFF) and ctrl.gains == design_iff(twin, fs=FS, bandwidth=80.0)
    save_controller(ctrl, tmp_path / "again.json")
    assert load_gains(tmp_path / "again.json") == ctrl.gains

    # simulate: the conformance kit (step() == the compiled loop, reset, safe action, limits, ...) and the CLI
    check_controller(lambda: IFF(ctrl.gains))
    sim = ps.simulate(twin, controller=IFF(ctrl.gains), reference=ps.sine_reference(20.0), duration=0.2, fs=FS)
    assert sim.u.shape[0] == 2000 and np.isfinite(sim.x).all()
    assert main(["simulate", "--controller", str(f), "--reference", "sine:20", "--duration", "0.05", "--no-figure",
                 "--out", str(tmp_path / "sim")]) == 0

    # C export: the kernel translated from its source, bit-identical over NaN bursts and both limits
    _, c_text = c_source(ctrl, "iff")
    assert "enum {\n    P_DT = 0," in c_text and "s[S_I] += p[P_DT] * e;" in c_text
    assert ctrl.supervisor.enabled  # on by default for a family with a voltage range
    ctrl.supervisor = py_sup = Supervisor.off()  # the kernel alone: the offset bursts below would trip it
    c = load_c(ctrl, "iff", build_dir=tmp_path / "c", cc=c_compiler)
    y = sim.y[:, 0].copy()
    y[100:105] = np.nan
    y[300:400] += 50e-6
    y[600:700] -= 50e-6
    R = ps.sine_reference(20.0).sample(y.shape[0], 1.0 / FS)
    py = IFF(ctrl.gains)
    py.supervisor = py_sup
    u_py = np.array([py.step(y[k], R[k, 0]) for k in range(y.shape[0])])
    u_c, _ = c.run(y, R[:, 0])
    assert np.any(u_py == 7.5) and np.any(u_py == 0.0)
    np.testing.assert_array_equal(u_c, u_py)
    np.testing.assert_array_equal(c.state, py.state)
    # FMU export (FMI 2.0 co-simulation, checked by FMPy): the same C behind the FMI wrapper, its design read-only
    from piezostage.deploy.fmu import FMUSlave, export_controller_fmu, run_controller_fmu, validate_fmu

    fmu = export_controller_fmu(ctrl, tmp_path / "iff.fmu", cc=c_compiler)
    assert validate_fmu(fmu.path) == [] and fmu.model_identifier == "piezo_iff_test"
    np.testing.assert_array_equal(run_controller_fmu(fmu.path, y, R[:, 0])[0], u_py)
    with FMUSlave(fmu.path) as s:
        assert s.get("design.ki") == ctrl.gains.ki and s.vars["design.ki"].unit == "V/(m s)"

    # the study: config validation, design, experiments, report (labels from the registry)
    cfg = parse_config({"study": {"name": "extra", "controllers": ["iff-test", "pid"], "design_model": "nominal",
                                  "fs_hz": FS},
                        "experiment": [{"name": "sine-50hz", "reference": {"kind": "sine", "frequency_hz": 50.0},
                                        "duration_s": 0.06, "window_s": 0.04}]})
    assert cfg.all_controllers == ("pid", "iff-test")
    res_dir = tmp_path / "study"
    run_study(cfg, res_dir, jobs=1, figures=True)
    metrics = json.loads((res_dir / "metrics.json").read_text())
    rec = [r for r in metrics["experiments"] if r["controller"] == "iff-test"]
    assert len(rec) == 1 and rec[0]["status"] == "ok" and rec[0]["e_rms_permille"] > 0
    md = (res_dir / "report.md").read_text()
    html = (res_dir / "report.html").read_text()
    assert "| I + FF (test family) |" in md and "I + FF (test family)" in html
    # the figures draw it in its registered colour, with its label in the legend
    svg = [f.read_text() for f in sorted(res_dir.glob("*sine-50hz*.svg"))]
    assert svg and any("#17becf" in s and "I + FF (test family)" in s for s in svg)


def test_unknown_and_duplicate_families_are_clear_errors():
    with pytest.raises(ParameterError, match="unknown controller 'lqg'; known controllers: aismc, pid, smc, smc-pi"):
        registry.family("lqg")
    with pytest.raises(ParameterError, match="already registered"):
        registry.register(registry.family("pid"))
    with pytest.raises(ParameterError, match="already belongs to family 'pid'"):
        registry.register(dataclasses.replace(registry.family("pid"), name="pid-copy"))
    with pytest.raises(ParameterError, match="family name must be"):
        dataclasses.replace(EXTRA, name="Bad Name")
    with pytest.raises(ParameterError, match="kernel must be a numba.njit function"):
        dataclasses.replace(EXTRA, kernel=iff_step.py_func)
    with pytest.raises(ParameterError, match="monitors must map names to state indices"):
        dataclasses.replace(EXTRA, monitors={"x": 99})
    with pytest.raises(ParameterError, match="is built in and cannot be removed"):
        registry.unregister("aismc")
    from piezostage.experiments import parse_config
    from piezostage.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown controller 'iff-test' in study.controllers; known controllers: "
                                          "aismc, pid, smc, smc-pi"):
        parse_config({"study": {"controllers": ["iff-test"]},
                      "experiment": [{"name": "a", "reference": {"kind": "multi"}, "duration_s": 0.1, "window_s": 0.05}]})


def test_the_builtin_dispatch_is_generated_from_the_registry():
    """controllers/_dispatch.py (the integer kinds of the cached loop) is the rendering of the built-in
    families: regenerate it with `python -m piezostage.controllers._dispatch_gen` after adding one"""
    from piezostage.controllers import _dispatch
    from piezostage.controllers.families import BUILTIN
    from piezostage.controllers.openloop import openloop_step

    from piezostage.controllers import _lanes

    assert Path(_dispatch.__file__).read_text() == render_dispatch(), \
        "controllers/_dispatch.py is out of date: run python -m piezostage.controllers._dispatch_gen"
    assert Path(_lanes.__file__).read_text() == render_lanes(), \
        "controllers/_lanes.py is out of date: run python -m piezostage.controllers._dispatch_gen"
    kinds = [registry.builtin_kind(f.kernel) for f in BUILTIN]
    assert registry.builtin_kind(openloop_step) == 0 and sorted(kinds) == list(range(1, len(BUILTIN) + 1))
    assert registry.builtin_names() == tuple(f.name for f in BUILTIN) == registry.names()[:len(BUILTIN)]
    assert registry.builtin_kind(iff_step) == -1
    # the rendering follows the families given (a family added to families.py gets the next kind) ...
    text = render_dispatch(BUILTIN[1:3])
    assert "if kind == 1:\n        return pid_step(" in text and "if kind == 2:\n        return smc_step(" in text
    assert "aismc_step" not in text and "kind == 3" not in text
    # ... and a built-in kernel lives in the package (a run-time family runs through the uncached loop)
    with pytest.raises(ParameterError, match="must live in piezostage.controllers"):
        render_dispatch(BUILTIN + (EXTRA,))


def test_report_labels_and_colours_are_views_of_the_registry(extra):
    from piezostage.reports.experiment_figures import LABELS
    from piezostage.reports.figures import CONTROLLER_COLORS

    assert LABELS["iff-test"] == "I + FF (test family)" and CONTROLLER_COLORS["iff-test"] == "#17becf"
    assert LABELS["aismc"] == "AISMC (proposed)" and CONTROLLER_COLORS["reference"] == "#000000"
    assert list(LABELS)[:4] == ["aismc", "pid", "smc", "smc-pi"]


# ------------------------------------------------------------------------------------------------
# Layout
# ------------------------------------------------------------------------------------------------
def test_layout_binds_the_kernel_constants_and_the_c_enum():
    ns = {"__name__": "fake"}
    lay = Layout("DT R0:3 K", c_prefix="S_", tail="TAB", bind=ns)
    assert (ns["_DT"], ns["_R0"], ns["_K"], ns["_TAB"]) == (0, 1, 4, 5) and lay.size == 5 and len(lay) == 5
    assert lay["K"] == 4 and lay["TAB"] == 5 and "TAB" in lay and "X" not in lay
    assert lay.field_of("_K") == "K" and lay.field_of("K") is None and lay.c_name("R0") == "S_R0"
    assert lay.c_enum().splitlines() == ["    S_DT = 0,", "    S_R0 = 1,  /* 3 slots */", "    S_K = 4,",
                                         "    S_TAB = 5  /* variable-length data from here */"]
    more = lay.extend("A B", tail="W", bind=ns)
    assert (ns["_A"], ns["_B"], ns["_W"], more.size) == (5, 6, 7, 7) and more.c_prefix == "S_"
    with pytest.raises(ParameterError, match="declared twice"):
        Layout("A B A")
    with pytest.raises(ParameterError, match="NAME or NAME:n"):
        Layout("A 2B")
    with pytest.raises(ParameterError, match="clashes with _A = 5"):
        Layout("Z A", bind=ns)


def test_builtin_layouts_match_the_packed_vectors(twin):
    """the layout sizes are the lengths the gain sets pack and the controllers allocate"""
    for fam, gains in ((registry.family("aismc"), ps.design_aismc(twin, fs=FS, auto=False)),
                       (registry.family("pid"), ps.design_pid(twin, fs=FS)),
                       (registry.family("smc"), ps.design_smc(twin, fs=FS)),
                       (registry.family("smc-pi"), ps.design_smc_pi(twin, fs=FS))):
        b = fam.make(gains).kernel
        assert b.params.shape[0] >= fam.params.size and b.state0.shape[0] >= fam.state.size, fam.name
        if fam.params.tail is None:
            assert b.params.shape[0] == fam.params.size, fam.name
        if fam.state.tail is None:
            assert b.state0.shape[0] == fam.state.size, fam.name
        assert all(0 <= i < fam.state.size for i in fam.monitors.values())
        assert b.monitors == fam.monitors
