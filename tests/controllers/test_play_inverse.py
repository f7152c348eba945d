"""The controllers' compensation of an identified input-side play hysteresis (AISMC, PID).

The compiled inverse (controllers._common.play_inverse, states derived from the forward operators'
outputs) against the forward operator of the plant kernel's structure and against the analytic
inverse of models.hysteresis.PrandtlIshlinskii; then closed loops on the twin with input plays.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers._common import (IP_SIZE, MAX_INPUT_PLAY, pack_input_play, play_forward,
                                            play_inverse)
from piezostage.errors import ParameterError
from piezostage.models.hysteresis import PrandtlIshlinskii, play_outputs

PLAYS = ((0.6, 0.08), (0.25, 0.10), (2.0, 0.04), (1.2, 0.06))  # deliberately unsorted


def _forward_path(u, plays):
    """w = (1 - sum w_i) u + sum w_i F_{r_i}[u], plays at rest on u[0] (the plant kernel's structure)"""
    r = np.array([q[0] for q in sorted(plays)])
    w = np.array([q[1] for q in sorted(plays)])
    F = play_outputs(u, r, states0=np.full(r.size, u[0]))
    return (1 - w.sum()) * u + F @ w


def test_inverse_undoes_the_forward_operator():
    """for a random path u the compiled inverse of the forward output gives u back (1e-12 V), with the
    controller keeping only the forward states, and agrees with the analytic PI inverse"""
    rng = np.random.default_rng(3)
    u = np.cumsum(rng.normal(0, 0.4, 3000)).clip(-5, 12) + 3.0
    w = _forward_path(u, PLAYS)
    p = pack_input_play(PLAYS)
    s = np.full(MAX_INPUT_PLAY, u[0])
    back = np.empty_like(u)
    for k in range(u.size):
        back[k] = play_inverse(p, 0, s, 0, w[k])
        assert play_forward(p, 0, s, 0, back[k]) == pytest.approx(w[k], abs=1e-12)
    np.testing.assert_allclose(back, u, atol=1e-12)
    order = sorted(PLAYS)
    fwd = PrandtlIshlinskii.from_arrays(1 - sum(q[1] for q in order), [q[1] for q in order], [q[0] for q in order],
                                        states0=[u[0]] * len(order))
    np.testing.assert_allclose(fwd.inverse().simulate(w), u, atol=1e-9)


def test_inverse_stays_consistent_when_the_output_is_clipped():
    """the forward states follow the voltage applied: after a clipped stretch the next inverse is again exact"""
    p = pack_input_play(PLAYS)
    s = np.zeros(MAX_INPUT_PLAY)
    for w in np.linspace(0, 12, 50):  # beyond the 7.5 V limit: clip as a controller does
        play_forward(p, 0, s, 0, min(play_inverse(p, 0, s, 0, w), 7.5))
    u_path = np.concatenate((np.linspace(0, 7.5, 50), np.linspace(7.5, 2.0, 40)))
    for u in u_path[50:]:
        s_check = s.copy()
        w = play_forward(p, 0, s_check, 0, u)
        assert play_inverse(p, 0, s, 0, w) == pytest.approx(u, abs=1e-12)
        play_forward(p, 0, s, 0, u)


def test_no_plays_is_the_identity_and_bad_plays_are_refused():
    p = np.zeros(IP_SIZE)
    s = np.zeros(MAX_INPUT_PLAY)
    assert play_inverse(p, 0, s, 0, 1.234) == 1.234 and play_forward(p, 0, s, 0, 1.234) == 1.234
    with pytest.raises(ParameterError, match="sum to less than 1"):
        pack_input_play(((0.5, 0.6), (1.0, 0.5)))
    with pytest.raises(ParameterError, match="distinct radii"):
        ps.PIDGains(fs=1e4, ki=1.0, input_play=((0.5, 0.1), (0.5, 0.2)))
    with pytest.raises(ParameterError, match="at most 8"):
        ps.PIDGains(fs=1e4, ki=1.0, input_play=tuple((0.1 * (i + 1), 0.01) for i in range(9)))


@pytest.fixture(scope="module")
def play_twin(twin):
    return twin.replace(realism=twin.realism.replace(input_play=PLAYS))


def _rms(stage, ctrl):
    res = ps.simulate(stage, controller=ctrl, reference=ps.multi_reference(), duration=0.3, fs=1e4, seed=1)
    w = res.window(0.15)
    return float(np.sqrt(np.mean(res.error[w, 0] ** 2)) / np.ptp(res.r[w, 0]) * 1e3)


def test_aismc_and_pid_compensate_the_plays(twin, play_twin):
    """on the twin with input plays, gains that know the plays track at least 2x better than the same gains
    without them, and on the twin without plays gains with empty plays are bit-identical to the field default"""
    g = ps.design_aismc(twin, fs=1e4, auto=False)
    pid = ps.design_pid(twin, fs=1e4)
    for gains, cls in ((g, ps.AISMC), (pid, ps.PID)):
        plain = _rms(play_twin, cls(gains))
        comp = _rms(play_twin, cls(dataclasses.replace(gains, input_play=PLAYS)))
        assert comp < 0.5 * plain, (cls.__name__, comp, plain)
    a = ps.simulate(twin, controller=ps.AISMC(g), reference=ps.multi_reference(), duration=0.05, fs=1e4, seed=1)
    b = ps.simulate(twin, controller=ps.AISMC(g.replace(input_play=())), reference=ps.multi_reference(),
                    duration=0.05, fs=1e4, seed=1)
    np.testing.assert_array_equal(a.u, b.u)


def test_gains_round_trip_with_plays():
    g = ps.AISMCGains(model=ps.StageParams(), fs=1e4, input_play=PLAYS)
    back = ps.AISMCGains.from_dict(g.to_dict())
    assert back == g and back.input_play == tuple(PLAYS)
    pid = ps.PIDGains(fs=1e4, ki=1.0, input_play=PLAYS)
    assert ps.PIDGains.from_dict(pid.to_dict()) == pid
