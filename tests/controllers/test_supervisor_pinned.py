"""The supervisor's pinned-output check (a controller's voltage at a limit while the error grows or asks for the
other direction: a sign error) and its integral safe action."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.registry import family
from piezostage.controllers.supervisor import TRIP_CAUSES, Supervisor, status_of, supervise
from piezostage.errors import ParameterError
from piezostage.models.statics import reachable_band
from piezostage.testing import with_input_sign_error

FS = 20_000.0
PINNED = TRIP_CAUSES[5]


def _run_kernel(sup, y, r, u):
    """the supervisor kernel alone over sequences of y [m], r [m] and the controller's u [V]"""
    q, w = sup.pack(FS), sup.state0()
    out = np.array([supervise(q, w, yk, rk, uk, 0.0) for yk, rk, uk in zip(y, r, u)])
    return out, status_of(w)


# only the pinned check: the others off
_ONLY_PIN = dict(error_time=0.0, range_time=0.0, activity_time=0.0, u_min=0.0, u_max=7.5, pin_error=2e-6,
                 pin_time=2e-3)


@pytest.mark.parametrize("case, trips", [
    ("catching up at u_max", False),         # a large step: saturated, the error shrinks
    ("overshoot at u_max", False),           # ... and the stage rings against the limit
    ("at rest against u_max", False),        # a reference beyond reach: constant error, right direction
    ("right direction at u_min", False),     # pushed down, the reference is below
    ("error grows at u_max", True),          # pushes as far as it can, the error still runs away
    ("sign error at u_min", True),           # at the lower limit, the reference above: a sign error
    ("sign error at u_max", True),
    ("limit to limit", False),               # bangs between the limits: the stretches never last 2 ms
])
def test_pinned_check_logic(case, trips):
    n = 200  # 10 ms
    t = np.arange(n) / FS
    u = np.full(n, 7.5)
    if case == "catching up at u_max":
        r, y = np.full(n, 60e-6), 60e-6 * (1 - np.exp(-t / 3e-3))
    elif case == "overshoot at u_max":
        r = np.full(n, 60e-6)
        y = 50e-6 * (1 - np.exp(-t / 1e-3) * np.cos(2 * np.pi * 400 * t))  # its error rises again by ~10 um
    elif case == "at rest against u_max":
        r, y = np.full(n, 90e-6), np.full(n, 80e-6)
    elif case == "right direction at u_min":
        u[:] = 0.0
        r, y = np.full(n, 1e-6), np.full(n, 5e-6)
    elif case == "error grows at u_max":
        r, y = 20e-6 + 2e-3 * t, np.full(n, 20e-6)  # the reference runs away at 2 mm/s
    elif case == "sign error at u_min":
        u[:] = 0.0
        r, y = np.full(n, 20e-6), np.full(n, 0.0)
    elif case == "sign error at u_max":
        r, y = np.full(n, 10e-6), np.full(n, 30e-6)
    else:
        u = np.where((np.arange(n) // 30) % 2 == 0, 7.5, 0.0)  # 1.5 ms at each limit
        r, y = np.full(n, 20e-6), np.full(n, 0.0)
    out, (cause, k) = _run_kernel(Supervisor(**_ONLY_PIN), y, r, u)
    if trips:
        assert TRIP_CAUSES[cause] == PINNED
        assert k == int(round(2e-3 * FS)) - 1  # the 40th sample at the limit (from sample 0)
        assert np.array_equal(out[:k], u[:k])  # the controller's voltage until the trip
    else:
        assert cause == 0 and k == -1 and np.array_equal(out, u)


def test_pinned_check_off_and_bad_settings():
    off = Supervisor(**{**_ONLY_PIN, "pin_time": 0.0})
    out, (cause, _) = _run_kernel(off, np.zeros(200), np.full(200, 20e-6), np.zeros(200))
    assert cause == 0
    with pytest.raises(ParameterError, match="u_max"):
        Supervisor(u_min=1.0, u_max=1.0)
    with pytest.raises(ParameterError, match="pin_error"):
        Supervisor(pin_error=-1e-6)
    with pytest.raises(ParameterError, match="action"):
        Supervisor(action="pid")


@pytest.fixture(scope="module")
def sign_errors(twin):
    pid = family("pid").design_gains(twin, fs=FS)
    aismc = ps.AISMC(ps.design_aismc(twin, fs=FS, auto=False))
    return {"pid": ps.PID(dataclasses.replace(pid, kp=-pid.kp, ki=-pid.ki, kd=-pid.kd)),
            "aismc": with_input_sign_error(aismc)}


@pytest.mark.parametrize("name", ["pid", "aismc"])
def test_sign_error_trips_within_5ms_and_the_stage_rests_inside_its_travel(twin, sign_errors, name):
    ctrl = sign_errors[name]
    sup = ctrl.supervisor
    assert sup.pin_time == 2e-3 and sup.u_min == 0.0 and sup.u_max == 7.5
    res = ps.simulate(twin, controller=ctrl, reference=ps.transient_reference(), duration=0.05, fs=FS)
    assert res.tripped[0] and res.trip_causes[0] == PINNED
    assert 0 < res.trip_time[0] <= 5e-3
    lo, hi = reachable_band(twin.x)
    tail = res.x[-int(0.01 * FS):, 0]
    assert np.all((tail > -1e-6) & (tail < hi)) and np.ptp(tail) < 0.5e-6
    # without the supervisor, nothing else notices: the error stays below its bound, the stage at rest at 0
    ctrl.supervisor = Supervisor.off()
    try:
        off = ps.simulate(twin, controller=ctrl, reference=ps.transient_reference(), duration=0.05, fs=FS)
    finally:
        ctrl.supervisor = sup
    e = np.abs(off.r[:, 0] - off.y[:, 0])
    assert e[-200:].min() > 10e-6 and e.max() < sup.error_bound


def test_integral_action_brings_the_stage_to_its_safe_position(twin, sign_errors):
    ctrl = sign_errors["pid"]
    sup = ctrl.supervisor
    lo, hi = reachable_band(twin.x)
    assert lo < sup.safe_position < hi and sup.safe_gain > 0
    ctrl.supervisor = dataclasses.replace(sup, action="integral")
    try:
        res = ps.simulate(twin, controller=ctrl, reference=ps.transient_reference(), duration=0.3, fs=FS)
        k = int(round(res.trip_time[0] * FS))
        assert res.tripped[0] and res.trip_causes[0] == PINNED
        # the steps after the trip are bounded by the ramp rate (+ one DAC step), the voltage inside its range
        assert np.abs(np.diff(res.u[k + 5:, 0])).max() <= sup.ramp_rate / FS + 0.01
        assert res.u[k:, 0].min() >= sup.u_min and res.u[k:, 0].max() <= sup.u_max
        tail = res.x[-int(0.02 * FS):, 0]
        assert np.abs(tail - sup.safe_position).max() < 0.2e-6, "at rest at the safe position"
        # step() gives the loop's trip (the same kernel)
        ctrl.reset()
        R = ps.transient_reference().sample(res.n_steps, 1 / FS)
        for i in range(k + 1):
            ctrl.step(res.y[i, 0], R[i, 0], R[i, 1], R[i, 2])
        assert round(ctrl.trip_time * FS) == k and ctrl.trip_cause == PINNED
    finally:
        ctrl.supervisor = sup


def test_no_model_no_pinned_check():
    s = Supervisor.default_for(ps.PIDGains(fs=FS, kp=1e4))
    assert s.pin_time == 0.0 and s.u_min == 0.0
