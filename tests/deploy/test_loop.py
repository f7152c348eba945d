"""RealTimeLoop + TwinInterface: lockstep == simulate(), safety stops, recordings, pacing."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest

import piezostage as ps
from piezostage.deploy import (
    InterfaceBase,
    LoopResult,
    RealTimeLoop,
    SafetyLimits,
    SafetyStopError,
    StageInterface,
    TwinInterface,
    load_recording,
)
from piezostage.errors import ParameterError

FS = 10_000.0


class FakeStage(InterfaceBase):
    """a scripted stage: y from a function of the period, records every write"""

    def __init__(self, y_of_k, fail_at=None, exc=RuntimeError):
        self.y_of_k, self.fail_at, self.exc = y_of_k, fail_at, exc
        self.writes, self.events, self.k = [], [], 0

    def open(self):
        self.events.append("open")
        self.k = 0

    def read(self):
        if self.fail_at is not None and self.k == self.fail_at:
            raise self.exc("sensor cable unplugged")
        return self.y_of_k(self.k)

    def write(self, u):
        self.writes.append(u)
        self.k += 1

    def close(self):
        self.events.append("close")


def test_protocol():
    assert isinstance(FakeStage(lambda k: 0.0), StageInterface)
    assert isinstance(TwinInterface(fs=FS), StageInterface)


@pytest.mark.parametrize("kind", ["aismc", "pid"])
def test_lockstep_reproduces_simulate(twin, aismc_gains, kind):
    gains = aismc_gains if kind == "aismc" else ps.design_pid(twin, fs=FS)
    ctrl = ps.controllers.serialization.controller_from_gains(gains)
    ref = ps.sine_reference(50.0)
    sim = ps.simulate(twin, duration=0.6, fs=FS, controller=ctrl, reference=ref, seed=4)  # > 1 noise block
    state_sim = ctrl.state
    iface = TwinInterface(twin, fs=FS, seed=4, substeps=sim.substeps)
    res = RealTimeLoop(ctrl, iface, ref, FS, 0.6, realtime=False, end_voltage="hold").run()
    np.testing.assert_array_equal(res.y, sim.y)
    np.testing.assert_array_equal(res.r, sim.r)
    np.testing.assert_array_equal(ctrl.state, state_sim)
    # the voltage the twin held on the last period is the simulator's last u
    np.testing.assert_array_equal(iface.u_applied, sim.u[-1])
    assert res.complete and res.overruns == 0 and np.all(np.isnan(res.lateness))


def test_lockstep_two_coupled_axes(twin):
    ctrls = {a: ps.AISMC(ps.design_aismc(twin, fs=FS, axis=a, auto=False)) for a in "xy"}
    refs = {"x": ps.sine_reference(20.0), "y": ps.sine_reference(30.0, bias=15e-6)}
    sim = ps.simulate(twin, duration=0.1, fs=FS, controller=ctrls, reference=refs, axis=("x", "y"), seed=2)
    res = RealTimeLoop([ctrls["x"], ctrls["y"]], TwinInterface(twin, fs=FS, axis=("x", "y"), seed=2),
                       [refs["x"], refs["y"]], FS, 0.1, realtime=False).run()
    assert res.y.shape == (1000, 2)
    np.testing.assert_array_equal(res.y, sim.y)


def test_reference_with_and_without_derivatives(twin, aismc_gains):
    """(n,) samples reach the controller as NaN derivatives, exactly as in simulate"""
    ref = ps.sine_reference(50.0)
    samples = ref.sample(1000, 1 / FS)[:, 0]
    ctrl = ps.AISMC(aismc_gains)
    sim = ps.simulate(twin, duration=0.1, fs=FS, controller=ctrl, reference=samples)
    res = RealTimeLoop(ctrl, TwinInterface(twin, fs=FS), samples, FS, 0.1, realtime=False).run()
    np.testing.assert_array_equal(res.y, sim.y)
    res_d = RealTimeLoop(ctrl, TwinInterface(twin, fs=FS), ref, FS, 0.1, realtime=False).run()
    assert not np.array_equal(res_d.u, res.u)  # the analytic derivatives do change the run


def test_safety_stop_y_range(aismc_gains, tmp_path):
    stage = FakeStage(lambda k: 1e-6 * k)  # a runaway measurement
    loop = RealTimeLoop(ps.AISMC(aismc_gains), stage, 10e-6, FS, 0.1, realtime=False, recording=tmp_path / "r.npz",
                        limits=SafetyLimits(y_min=-5e-6, y_max=50e-6, u_safe=0.5))
    with pytest.raises(SafetyStopError, match=r"sample 51 .*y = 5.1e-05 m outside.*u_safe = 0.5 V") as info:
        loop.run()
    err = info.value
    assert err.reason == "y_range" and err.sample == 51
    assert stage.writes[-1] == 0.5 and len(stage.writes) == 52 and stage.events == ["open", "close"]
    rec = load_recording(tmp_path / "r.npz")
    assert rec.n_steps == 52 and rec.stop_reason == "y_range" and rec.u[-1, 0] == 0.5
    np.testing.assert_array_equal(rec.y, err.result.y)


def test_safety_stop_nonfinite(aismc_gains):
    stage = FakeStage(lambda k: 10e-6 if k < 30 else math.nan)
    loop = RealTimeLoop(ps.AISMC(aismc_gains), stage, 10e-6, FS, 0.1, realtime=False,
                        limits=SafetyLimits(max_nonfinite=5))
    with pytest.raises(SafetyStopError, match="6 consecutive non-finite") as info:
        loop.run()
    res = info.value.result
    assert info.value.reason == "nonfinite_y" and res.n_steps == 36
    held = res.u[30:35, 0]
    assert np.all(held == res.u[29, 0])  # the controller holds its last output meanwhile


def test_safety_stop_u_range_and_interface_error(aismc_gains):
    with pytest.raises(SafetyStopError, match="u = .* V outside") as info:
        RealTimeLoop(ps.AISMC(aismc_gains), FakeStage(lambda k: 0.0), 30e-6, FS, 0.05, realtime=False,
                     limits=SafetyLimits(u_max=0.5)).run()
    assert info.value.reason == "u_range"
    stage = FakeStage(lambda k: 10e-6, fail_at=7)
    with pytest.raises(SafetyStopError, match="read\\(\\) failed.*unplugged") as info:
        RealTimeLoop(ps.AISMC(aismc_gains), stage, 10e-6, FS, 0.05, realtime=False).run()
    assert info.value.reason == "interface" and stage.writes[-1] == 0.0 and stage.events[-1] == "close"


def test_interrupt_leaves_complete_recording(aismc_gains, tmp_path):
    stage = FakeStage(lambda k: 10e-6, fail_at=123, exc=KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt):
        RealTimeLoop(ps.AISMC(aismc_gains), stage, 10e-6, FS, 1.0, realtime=False, recording=tmp_path / "i.npz").run()
    rec = load_recording(tmp_path / "i.npz")
    assert rec.stop_reason == "interrupted" and rec.n_steps == 124 and stage.writes[-1] == 0.0


_KILLED = """
import os, sys
import piezostage as ps
from piezostage.deploy import RealTimeLoop, InterfaceBase
class Dying(InterfaceBase):
    def __init__(self): self.k = 0
    def open(self): pass
    def close(self): pass
    def read(self):
        if self.k == 2600:
            import time; time.sleep(0.5)   # let the checkpoint thread finish what it was given
            os._exit(3)                    # a hard kill: no finally, no final recording
        return 10e-6
    def write(self, u): self.k += 1
ctrl = ps.AISMC(ps.design_aismc(ps.digital_twin(), fs=1e4, auto=False))
RealTimeLoop(ctrl, Dying(), 10e-6, 1e4, 1.0, realtime=False, recording=sys.argv[1], checkpoint_every=0.1).run()
"""


def test_checkpoints_survive_a_hard_kill(tmp_path):
    path = tmp_path / "long.npz"
    proc = subprocess.run([sys.executable, "-c", _KILLED, str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3, proc.stderr
    assert not path.exists()
    rec = load_recording(path)
    assert rec.stop_reason == "killed" and rec.n_steps == 2000  # 20 segments of 1000 periods
    assert np.all(rec.y == 10e-6) and np.all(np.isfinite(rec.u))
    np.testing.assert_array_equal(rec.t, np.arange(2000) * (1.0 / 1e4))  # as simulate: k dt


def test_checkpoint_segments_replaced_by_final_recording(aismc_gains, twin, tmp_path):
    path = tmp_path / "run.npz"
    res = RealTimeLoop(ps.AISMC(aismc_gains), TwinInterface(twin, fs=FS), ps.sine_reference(10.0), FS, 0.25,
                       realtime=False, recording=path, checkpoint_every=0.05).run()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]
    rec = load_recording(path)
    assert isinstance(rec, LoopResult) and rec.complete and rec.meta["units"]["u"] == "V"
    for name in ("t", "r", "y", "u", "compute"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(res, name))


def test_paced_run(aismc_gains, twin):
    """a paced 1 kHz run takes its duration on the wall clock and records lateness for every period"""
    gains = ps.design_aismc(twin, fs=1000.0, auto=False)
    t0 = time.perf_counter()
    res = RealTimeLoop(ps.AISMC(gains), TwinInterface(twin, fs=1000.0), ps.sine_reference(5.0), 1000.0, 0.3).run()
    wall = time.perf_counter() - t0
    assert wall >= 0.3
    assert res.realtime and res.n_steps == 300 and np.all(np.isfinite(res.lateness)) and np.all(res.lateness >= 0)
    # pacing statistics are reported, never early (lateness >= 0 above); how late a shared machine
    # runs is a figure of benchmarks/bench_deploy.py, not a property to assert here
    st = res.pacing()
    assert {"lateness_p50_us", "lateness_p99_us"} <= set(st) and st["lateness_p50_us"] >= 0.0
    assert 0 <= res.overruns <= res.n_steps


def test_lateness_limit(aismc_gains):
    def y(k):
        if k == 20:
            time.sleep(0.02)  # a 20 ms stall of the PC
        return 10e-6

    with pytest.raises(SafetyStopError, match="after its deadline") as info:
        RealTimeLoop(ps.AISMC(aismc_gains), FakeStage(y), 10e-6, FS, 0.05,
                     limits=SafetyLimits(max_lateness=5e-3)).run()
    assert info.value.reason == "lateness" and info.value.result.overruns >= 1


def test_validation(aismc_gains, twin):
    ctrl = ps.AISMC(aismc_gains)
    with pytest.raises(ParameterError, match="controller runs at 10000 Hz but the loop at fs=5000"):
        RealTimeLoop(ctrl, TwinInterface(twin, fs=5000.0), 10e-6, 5000.0, 0.1)
    with pytest.raises(ParameterError, match="object has no open"):
        RealTimeLoop(ctrl, object(), 10e-6, FS, 0.1)
    with pytest.raises(ParameterError, match=".npz"):
        RealTimeLoop(ctrl, TwinInterface(twin, fs=FS), 10e-6, FS, 0.1, recording="x.csv")
    with pytest.raises(ParameterError, match="y_max must be > y_min"):
        SafetyLimits(y_min=1e-6, y_max=0.0)
    with pytest.raises(ParameterError, match="u_safe must lie within"):
        SafetyLimits(u_min=1.0, u_max=2.0)
    with pytest.raises(ps.errors.PiezostageError, match="before open"):
        TwinInterface(twin, fs=FS).read()


def test_c_controller_in_the_loop(aismc_gains, twin, c_compiler):
    """the exported C code runs in the loop like the Python controller (bit-identical run)"""
    from piezostage.deploy import load_c

    c = load_c(aismc_gains, "ctl", cc=c_compiler)
    ref = ps.sine_reference(50.0)
    a = RealTimeLoop(c, TwinInterface(twin, fs=FS), ref, FS, 0.1, realtime=False).run()
    b = RealTimeLoop(ps.AISMC(aismc_gains), TwinInterface(twin, fs=FS), ref, FS, 0.1, realtime=False).run()
    np.testing.assert_array_equal(a.u, b.u)


def test_fifo_priority(aismc_gains, twin):
    """priority= runs the loop under SCHED_FIFO and restores the scheduler afterwards"""
    import os

    if not hasattr(os, "sched_setscheduler"):
        pytest.skip("no POSIX real-time scheduler here")
    before = os.sched_getscheduler(0)
    gains = ps.design_aismc(twin, fs=1000.0, auto=False)
    try:
        res = RealTimeLoop(ps.AISMC(gains), TwinInterface(twin, fs=1000.0), 10e-6, 1000.0, 0.05, priority=10).run()
    except ps.errors.PiezostageError as exc:
        assert "SCHED_FIFO" in str(exc) and "priority=None" in str(exc)
        pytest.skip(f"SCHED_FIFO not permitted here: {exc}")
    assert res.n_steps == 50 and os.sched_getscheduler(0) == before
