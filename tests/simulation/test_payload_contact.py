"""Payload, contact and input-side play hysteresis in the compiled plant, against solve_ivp."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import piezostage as ps
from piezostage.errors import ParameterError
from piezostage.models import Realism, StageParams


def reference_rhs(p: StageParams, r: Realism):
    """an independent right-hand side: Eq. (6) with the payload's mass, the unilateral contact and
    the amplifier lag (the other realism items are off in these tests)"""
    m = p.m + r.payload_mass
    kc = r.contact_stiffness * p.k
    cc = r.contact_damping
    w_a = 2 * np.pi * r.amp_bandwidth

    def f(t, s, u):
        x, v, z, ua = s
        F = p.T * p.k_am * (ua if w_a > 0 else u)
        c = p.b + p.beta1 * p.sigma0 + p.beta2
        psi = p.psi[1] * x**3
        fc = max(0.0, kc * (x - r.contact_position) + cc * v) if x > r.contact_position else 0.0
        acc = (F - c * v - p.k * x - psi - p.beta0 * z + p.beta1 * p.sigma1 * abs(v) * z - fc) / m
        return [v, acc, p.sigma0 * v - p.sigma1 * abs(v) * z, w_a * (u - ua) if w_a > 0 else 0.0]

    return f


def play_reference(u, ops):
    """w0 u + sum w_i play_{r_i}[u], sample by sample from relaxed operators at u[0]"""
    y = np.full(len(ops), u[0])
    w0 = 1.0 - sum(w for _, w in ops)
    out = np.empty_like(u)
    for k, uk in enumerate(u):
        for i, (rad, _) in enumerate(ops):
            y[i] = min(max(y[i], uk - rad), uk + rad)
        out[k] = w0 * uk + sum(w * yi for (_, w), yi in zip(ops, y))
    return out


def reference_open_loop(p, r, u_samples, fs):
    f = reference_rhs(p, r)
    s = np.zeros(4)
    held = np.clip(u_samples, p.u_min, p.u_max)
    seen = play_reference(held, r.input_play) if r.input_play else held
    xs = np.empty(len(held))
    for k, u in enumerate(seen):
        xs[k] = s[0]
        s = solve_ivp(f, (0.0, 1.0 / fs), s, args=(u,), method="DOP853", rtol=1e-11, atol=1e-16).y[:, -1]
    return xs


BASE = dict(noise_rms=0.0, adc_bits=0, dac_bits=0, delay_samples=0, sensor_bandwidth=0.0, mode2_kappa=0.0,
            coupling_xy=0.0, mismatch=None)


@pytest.mark.parametrize("items", [
    {"payload_mass": 0.15},
    {"contact_stiffness": 0.3, "contact_position": 40e-6},
    {"contact_stiffness": 0.3, "contact_position": 40e-6, "contact_damping": 200.0, "payload_mass": 0.05},
    {"input_play": ((0.1, 0.2), (0.4, 0.2), (0.9, 0.15))},
], ids=["payload", "contact", "damped-contact-payload", "input-play"])
def test_open_loop_matches_solve_ivp(items):
    fs = 20e3
    n = 1600
    stage = ps.digital_twin(**BASE, **items)
    sig = ps.paper_multi()
    res = ps.simulate(stage, excitation=sig, duration=n / fs, fs=fs, substeps=10)
    x_ref = reference_open_loop(stage.true_params("x"), stage.realism, sig(res.t), fs)
    span = np.ptp(x_ref)
    assert span > 10e-6
    if "contact_stiffness" in items:  # the contact engages and releases during the run
        inside = x_ref > items["contact_position"]
        assert 0.1 < inside.mean() < 0.9 and np.count_nonzero(np.diff(inside.astype(int)) == 1) >= 2
    # RK4 on a force with a kink (contact): the error of one step across the kink is O(h^2)
    tol = 1e-5 if "contact_stiffness" in items else 1e-6
    assert np.max(np.abs(res.x[:, 0] - x_ref)) <= tol * span


def test_each_item_changes_the_response_and_off_is_the_bare_twin():
    fs, n = 20e3, 800
    sig = ps.paper_multi()
    x0 = ps.simulate(ps.digital_twin(**BASE), excitation=sig, duration=n / fs, fs=fs).x[:, 0]
    off = ps.digital_twin(**BASE, contact_position=1e-6, contact_damping=50.0)  # stiffness 0: no contact
    np.testing.assert_array_equal(ps.simulate(off, excitation=sig, duration=n / fs, fs=fs).x[:, 0], x0)
    for items in ({"contact_stiffness": 0.3, "contact_position": 40e-6}, {"input_play": ((0.3, 0.3),)}):
        x = ps.simulate(ps.digital_twin(**BASE, **items), excitation=sig, duration=n / fs, fs=fs).x[:, 0]
        assert np.max(np.abs(x - x0)) > 1e-2 * np.ptp(x0), items


def test_payload_slows_the_resonance():
    """the first overshoot of a voltage step comes sqrt(m_total / m) later with a payload"""
    fs = 100e3
    peaks = []
    for payload in (0.0, 0.15 * 1.05):  # the twin's true mass is 0.15 kg + 5 %: this doubles it
        res = ps.simulate(ps.digital_twin(**BASE, amp_bandwidth=0.0, payload_mass=payload), excitation=1.0,
                          duration=0.004, fs=fs)
        peaks.append(np.argmax(res.x[:, 0]) / fs)
    assert peaks[1] / peaks[0] == pytest.approx(np.sqrt(2.0), rel=0.05)


def test_contact_pushes_in_contact_and_never_pulls():
    from piezostage.models._kernels import pack_plant, plant_deriv

    p = StageParams()
    on = pack_plant(p, Realism.ideal().replace(contact_stiffness=0.5, contact_position=5e-6, contact_damping=2000.0))
    off = pack_plant(p, Realism.ideal())
    acc = lambda row, x, v: plant_deriv(row, x, v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0)[1]  # noqa: E731
    kc = 0.5 * p.k
    # pressed 1 um in, at rest: the spring pushes back
    assert acc(on, 6e-6, 0.0) == pytest.approx(acc(off, 6e-6, 0.0) - kc * 1e-6 / p.m, rel=1e-12)
    # moving in: spring and damper push
    assert acc(on, 6e-6, 1e-3) == pytest.approx(acc(off, 6e-6, 1e-3) - (kc * 1e-6 + 2.0) / p.m, rel=1e-12)
    # leaving fast (k_c d + c_c v < 0): no adhesion, the object does not pull
    assert acc(on, 6e-6, -1.0) == acc(off, 6e-6, -1.0)
    # outside: no force
    assert acc(on, 4e-6, 1e-3) == acc(off, 4e-6, 1e-3)


def test_the_object_stops_the_stage():
    fs = 20e3
    stage = ps.digital_twin(**BASE, contact_stiffness=1.0, contact_position=5e-6)
    res = ps.simulate(stage, excitation=4.0, duration=0.02, fs=fs)
    free = ps.simulate(ps.digital_twin(**BASE), excitation=4.0, duration=0.02, fs=fs)
    x, x_free = res.x[-1, 0], free.x[-1, 0]
    # the static balance k x_free = k x + k_c (x - x_c) (hysteresis aside: the same force on both)
    assert x == pytest.approx((x_free + 5e-6) / 2, rel=0.05)


def test_batched_equals_looped_with_the_new_items():
    fs = 20e3
    realism = Realism.ideal().replace(payload_mass=0.1, contact_stiffness=0.3, contact_position=14e-6,
                                      input_play=((0.2, 0.3),), delay_samples=2)
    p = StageParams()
    ctrl = ps.PID(ps.design_pid(p, fs=fs))
    ref = ps.multi_reference()
    one = ps.simulate(ps.models.Stage(x=p, realism=realism), controller=ctrl, reference=ref, duration=0.05, fs=fs)
    batch = ps.simulate_batch([p, p], ctrl, reference=ref, duration=0.05, fs=fs, realism=realism)
    np.testing.assert_array_equal(batch.x[:, 0], one.x[:, 0])
    np.testing.assert_array_equal(batch.u[:, 1], one.u[:, 0])


@pytest.mark.parametrize("kw, match", [
    ({"payload_mass": -0.1}, "payload_mass must be >= 0"),
    ({"contact_stiffness": -1.0}, "contact_stiffness must be >= 0"),
    ({"input_play": ((0.1, 0.6), (0.2, 0.6))}, "sum to at most 1"),
    ({"input_play": ((0.0, 0.1),)}, r"input_play\[0\] radius must be > 0"),
    ({"input_play": tuple((0.1 * (i + 1), 0.05) for i in range(9))}, "at most 8"),
    ({"input_play": 3}, "pairs"),
])
def test_bad_items(kw, match):
    with pytest.raises(ParameterError, match=match):
        Realism(**kw)
