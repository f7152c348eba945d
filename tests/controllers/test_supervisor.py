"""The supervisor after every controller step: bounds from the design, trips on an unstable loop within 5 ms
and brings the stage to rest inside its travel; never trips on the nominal designs; step() == the loops."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.aismc import AISMC
from piezostage.controllers.supervisor import TRIP_CAUSES, Supervisor
from piezostage.errors import ParameterError
from piezostage.models.statics import reachable_band

FS = 20_000.0


@pytest.fixture(scope="module")
def nominal(twin):
    return ps.design_aismc(twin, fs=FS, auto=False)


@pytest.fixture(scope="module")
def unstable(twin, nominal):
    """the AISMC forced far too aggressive: an LQR bandwidth 3x the design's rings the stage"""
    return ps.design_aismc(twin, fs=FS, bandwidth=3 * nominal.f_n, auto=False)


def test_defaults_derive_from_the_design(twin, nominal):
    sup = AISMC(nominal).supervisor
    lo, hi = reachable_band(nominal.model)
    assert sup.enabled and sup.action == "ramp" and sup.u_rest == nominal.model.u_min
    assert sup.y_min < min(0.0, lo) and sup.y_max > hi and sup.error_bound == pytest.approx(0.5 * (hi - lo))
    assert sup.activity_bound == pytest.approx(0.05 * (nominal.model.u_max - nominal.model.u_min))
    assert Supervisor.default_for(nominal) == sup == Supervisor.default_for(AISMC(nominal))
    assert Supervisor.default_for(nominal, action="hold").action == "hold"
    # a PID without feedforward knows no travel: the activity check only
    pid = ps.PIDGains(fs=FS, kp=1e4)
    s = Supervisor.default_for(pid)
    assert s.enabled and s.range_time == 0 and s.error_time == 0 and s.activity_time > 0
    # the open-loop 'controller' is not supervised
    assert not ps.OpenLoop(1 / FS).supervisor.enabled


def test_unstable_design_trips_within_5ms_and_the_stage_ends_at_rest(twin, unstable):
    ref = ps.transient_reference()
    res = ps.simulate(twin, controller=AISMC(unstable), reference=ref, duration=0.05, fs=FS)
    assert res.tripped[0], "the ringing loop must trip the supervisor"
    assert 0 < res.trip_time[0] <= 5e-3
    sup = AISMC(unstable).supervisor
    k = int(round(res.trip_time[0] * FS))
    # the safe action: a ramp at the bounded rate (the stage's DAC/delay chain in between), then rest
    cmd = np.abs(np.diff(res.u[k + 5:, 0]))
    assert cmd.max() <= sup.ramp_rate / FS + 0.01  # + one DAC step
    assert res.u[-1, 0] == pytest.approx(sup.u_rest, abs=1e-3)
    lo, hi = reachable_band(twin.x)
    tail = res.x[-int(0.01 * FS):, 0]  # the last 10 ms
    assert np.all((tail > -1e-6) & (tail < hi)), "the stage rests inside its travel"
    assert np.ptp(tail) < 0.5e-6, "at rest"
    # without the supervisor the same loop rings beyond the travel
    off = AISMC(unstable)
    off.supervisor = Supervisor.off()
    res_off = ps.simulate(twin, controller=off, reference=ref, duration=0.05, fs=FS)
    assert not res_off.tripped[0] and np.abs(res_off.x[-200:, 0]).max() > 2 * hi


def test_hold_action_and_step_equals_the_loop(twin, unstable):
    """Python step() gives the compiled loop's voltages sample for sample, through the trip (no DAC
    quantisation: the voltage the kernel returns is the one applied, one sample later)"""
    plant = ps.digital_twin(dac_bits=0)
    ctrl = AISMC(unstable)
    ctrl.supervisor = dataclasses.replace(ctrl.supervisor, action="hold")
    ref = ps.transient_reference()
    res = ps.simulate(plant, controller=ctrl, reference=ref, duration=0.03, fs=FS)
    assert res.tripped[0] and ctrl.tripped and ctrl.trip_time == res.trip_time[0]
    k = int(round(res.trip_time[0] * FS)) + 1  # + the twin's one-sample delay
    assert np.all(res.u[k:, 0] == res.u[k - 1, 0])  # hold: the last voltage before the trip
    R = ref.sample(res.n_steps, 1 / FS)
    ctrl.reset()
    assert not ctrl.tripped and math.isnan(ctrl.trip_time) and ctrl.trip_cause == ""
    u = np.array([ctrl.step(res.y[i, 0], R[i, 0], R[i, 1], R[i, 2]) for i in range(res.n_steps)])
    np.testing.assert_array_equal(np.clip(u[:-1], 0.0, 7.5), res.u[1:, 0])
    assert ctrl.tripped and ctrl.trip_time == res.trip_time[0] and ctrl.trip_cause in TRIP_CAUSES.values()


def test_nominal_design_never_trips(twin, nominal):
    for ref, dur in ((ps.multi_reference(), 0.4), (ps.transient_reference(), 0.05), (ps.sine_reference(50.0), 0.1)):
        res = ps.simulate(twin, controller=AISMC(nominal), reference=ref, duration=dur, fs=FS)
        assert not res.tripped[0] and np.isnan(res.trip_time[0]) and res.trip_causes == ("",)


def test_batch_reports_trips(twin, nominal, unstable):
    plants = [twin.true_params("x")] * 2
    ctrls = [AISMC(nominal), AISMC(unstable)]
    res = ps.simulate_batch(plants, ctrls, reference=ps.transient_reference(), duration=0.03, fs=FS,
                            realism=twin.realism)
    assert list(res.tripped) == [False, True]
    assert np.isnan(res.trip_time[0]) and 0 < res.trip_time[1] <= 5e-3


def test_watched_monitor(twin, nominal):
    ctrl = AISMC(nominal)
    ctrl.supervisor = dataclasses.replace(ctrl.supervisor, watch="K_hat", watch_bound=1.0, watch_time=1e-3)
    res = ps.simulate(twin, controller=ctrl, reference=ps.transient_reference(), duration=0.01, fs=FS)
    assert res.tripped[0] and res.trip_causes[0] == TRIP_CAUSES[4]  # K_hat starts above 1 m/s^2
    bad = dataclasses.replace(ctrl.supervisor, watch="nope")
    with pytest.raises(ParameterError, match="not a monitor"):
        ctrl.supervisor = bad


def test_bad_supervisor_settings():
    with pytest.raises(ParameterError, match="y_max"):
        Supervisor(y_min=1e-6, y_max=0.0)
    with pytest.raises(ParameterError, match="action"):
        Supervisor(action="explode")
    with pytest.raises(ParameterError, match="error_time"):
        Supervisor(error_time=-1.0)
    with pytest.raises(ParameterError, match="unknown supervisor field"):
        Supervisor.from_dict({"enabled": True, "bound": 1})
    s = Supervisor(action="hold", u_rest=1.0)
    assert Supervisor.from_dict(s.to_dict()) == s


def test_supervisor_travels_with_the_controller_file(tmp_path, nominal):
    from piezostage.controllers.serialization import load_controller, save_controller

    ctrl = AISMC(nominal)
    custom = dataclasses.replace(ctrl.supervisor, action="hold", error_time=5e-3)
    ctrl.supervisor = custom
    save_controller(ctrl, tmp_path / "c.json")
    assert load_controller(tmp_path / "c.json").supervisor == custom
    ctrl.supervisor = None  # None switches it off
    save_controller(ctrl, tmp_path / "off.json")
    assert not load_controller(tmp_path / "off.json").supervisor.enabled
    save_controller(nominal, tmp_path / "gains.json")  # a gain set: the default supervisor
    assert load_controller(tmp_path / "gains.json").supervisor == Supervisor.default_for(nominal)


def test_realtime_loop_and_montecarlo_report_the_trip(twin, unstable):
    from piezostage.deploy import RealTimeLoop, TwinInterface

    ctrl = AISMC(unstable)
    res = RealTimeLoop(ctrl, TwinInterface(twin, fs=FS), ps.transient_reference(), FS, 0.02, realtime=False).run()
    assert res.complete and res.tripped[0] and 0 < res.trip_time[0] <= 5e-3
    assert res.trip_time[0] == ctrl.trip_time and res.meta["trip_time_s"] == [ctrl.trip_time]
    mc = ps.scale.monte_carlo(AISMC(unstable), "k=0.05:uniform", reference=ps.transient_reference(), duration=0.02,
                        draws=3, plant=twin, fs=FS)
    s = mc.summary()
    assert s["n_tripped"] == 3 and mc.tripped.all() and np.all((mc.trip_step > 0) & (mc.trip_step <= 100))


@pytest.mark.parametrize("fs", [10_000.0, 20_000.0])
def test_activity_is_fast_reversal_not_the_turn_of_a_smooth_reference(fs):
    """a noise-free voltage that follows a 20 Hz sine (2.5 V amplitude: each turn joins two runs of 5 V) is not
    activity; the same amplitude ringing at 1 kHz, or banging between the limits at 2 kHz, trips within 5 ms"""
    from piezostage.controllers.supervisor import status_of, supervise

    sup = Supervisor(error_time=0.0, range_time=0.0, u_min=0.0, u_max=7.5)
    t = np.arange(int(0.2 * fs)) / fs

    def trip_time(u):
        q, w = sup.pack(fs), sup.state0()
        for k, uk in enumerate(u):
            supervise(q, w, 0.0, 0.0, uk, 0.0)
            if status_of(w)[0]:
                return k / fs
        return None

    assert trip_time(3.75 + 2.5 * np.sin(2 * np.pi * 20.0 * t)) is None
    assert trip_time(3.75 + 2.5 * np.sin(2 * np.pi * 5.0 * t)) is None
    ring = 3.75 + np.where(t > 0.1, 2.5 * np.sin(2 * np.pi * 1000.0 * t), 0.0)
    assert 0.1 < trip_time(ring) <= 0.105
    bang = np.where((t > 0.1) & (np.floor(t * 4000.0) % 2 == 1), 7.5, 0.0)
    assert 0.1 < trip_time(bang) <= 0.105
