"""Conformance kit for controllers: the checks every piezostage controller must pass (in the spirit of
scikit-learn's ``check_estimator``); run it on your own controller family before you trust it.

    from piezostage.testing import check_controller
    check_controller(lambda: AISMC(design_aismc(model, fs=20e3, auto=False)))

``make_controller()`` must return a fresh controller (a ``KernelController``) each call. The checks
run a short closed loop on ``stage`` (default: the digital twin's nominal X model with 2 nm sensor
noise, no delay and no DAC quantisation, so that the simulator's held voltage is exactly the
controller output) at the controller's rate, tracking ``reference`` (default: a 10 Hz biased
sine). Every check raises ``AssertionError`` naming the property that failed.

Checks:
1. protocol: ``dt`` > 0, ``reset()``, ``step(y, r, r_dot=None, r_ddot=None) -> float``; a compiled
   kernel bundle with read-only params and valid monitor indices;
2. finite output for finite input (random measurements and references, also far off the range);
3. ``reset()`` gives identical runs (bit for bit);
4. the output stays within [u_min, u_max];
5. a non-finite measurement (nan, +inf, -inf) returns the last output (``u_safe`` on the first
   sample) and leaves the state untouched: the run continues as if the sample had not happened;
6. r_dot / r_ddot derived when not given: on a smooth reference the output is close to the one
   with the analytic derivatives, and much closer than with zero derivatives;
7. ``step()`` from Python equals the simulator's compiled run sample for sample, and leaves the
   same final state.
"""

from __future__ import annotations

import math

import numpy as np

import piezostage as ps
from piezostage.controllers.base import KernelBundle, KernelController

__all__ = ["check_controller", "kit_stage", "stress_inputs", "with_input_sign_error"]


def kit_stage(stage=None) -> ps.Stage:
    """the stage of the kit: ``stage`` (default the twin's nominal model with 2 nm noise) with no
    delay and no DAC quantisation, so that SimulationResult.u is the controller output itself"""
    if stage is None:
        p = ps.digital_twin().nominal_params("x")
        return ps.Stage(x=p, y=p, z=p, realism=ps.Realism.ideal().replace(noise_rms=2e-9), name="kit")
    return stage.replace(realism=stage.realism.replace(delay_samples=0, dac_bits=0, slew_rate=0.0))


def stress_inputs(gains, stage, *, fs: float, duration: float = 0.25, seed: int = 1, y=None):
    """(y, R) stress inputs of a controller at ``fs``: the y of a closed-loop run of ``stage`` on a 50 Hz sine
    (or the given ``y``) with a lost sample, a burst of lost samples, an inf, offset bursts of +-100 um that
    drive the output into both limits and lost samples while saturated; R the reference's (n, 3) samples

    ``gains``: the controller's gain set; ``duration`` [s]; ``seed`` of the noise.
    """
    from piezostage.controllers.serialization import controller_from_gains

    ref = ps.sine_reference(50.0)
    if y is None:
        sim = ps.simulate(stage, duration=duration, fs=fs, controller=controller_from_gains(gains), reference=ref,
                          seed=seed)
        y = sim.y[:, 0]
    y = np.array(y, dtype=float)
    k = y.shape[0] / 2500.0  # the positions below are for 2500 samples
    at = lambda i: int(round(i * k))  # noqa: E731
    y[at(400)] = np.nan                        # a single lost sample
    y[at(700):at(700) + 6] = np.nan            # a burst of lost samples
    y[at(900)] = np.inf
    y[at(1000):at(1120)] += 100e-6             # far off the reference: the output saturates
    y[at(1500):at(1620)] -= 100e-6             # (which limit depends on the law)
    y[at(1050)] = y[at(1560)] = np.nan         # lost samples while saturated: the held output is the clipped one
    return y, ref.sample(y.shape[0], 1.0 / fs)


def with_input_sign_error(ctrl: KernelController) -> KernelController:
    """a fault to test a supervisor with: the AISMC ``ctrl`` with its packed input gain g_u negated (a
    reversed amplifier), the same kernel, sampling period and supervisor"""
    from piezostage.controllers.aismc import PARAMS

    b = ctrl.kernel
    p = np.array(b.params)
    p[PARAMS["GU"]] = -p[PARAMS["GU"]]
    bad = KernelController(KernelBundle(step=b.step, params=p, state0=b.state0, monitors=b.monitors), ctrl.dt)
    bad.supervisor = ctrl.supervisor
    return bad


def _run(ctrl, y, r, rd=None, rdd=None):
    out = np.empty(len(y))
    for k in range(len(y)):
        out[k] = ctrl.step(y[k], r[k], None if rd is None else rd[k], None if rdd is None else rdd[k])
    return out


def check_controller(make_controller, *, stage=None, reference=None, duration: float = 0.03,
                     u_min: float = 0.0, u_max: float = 7.5, seed: int = 0) -> dict:
    """run every conformance check (module docstring) on controllers from ``make_controller``, a
    callable returning a fresh controller each call; ``stage`` (default :func:`kit_stage`),
    ``reference`` (default a 10 Hz sine), ``duration`` [s] of the closed-loop run, the voltage
    limits ``u_min``/``u_max`` [V] the output must respect, ``seed`` of the sensor noise and of the
    random inputs. Raises ``AssertionError`` naming the failed property; returns measured values."""
    info = {}
    c = make_controller()
    # 1. protocol ---------------------------------------------------------------------------------
    assert isinstance(c, KernelController), f"controller must be a KernelController, got {type(c).__name__}"
    assert isinstance(c, ps.Controller), "controller does not satisfy the Controller protocol"
    assert isinstance(c.dt, float) and c.dt > 0, f"dt must be a positive float, got {c.dt!r}"
    b = c.kernel
    assert hasattr(b.step, "py_func"), "the kernel step must be a compiled numba function"
    assert not b.params.flags.writeable, "kernel params must be read-only"
    for name, idx in b.monitors.items():
        assert 0 <= idx < b.state0.size, f"monitor {name!r} index {idx} outside the state (size {b.state0.size})"
    u = c.step(1e-5, 1e-5)
    assert isinstance(u, float), f"step() must return a float, got {type(u).__name__}"
    fs = 1.0 / c.dt
    st = kit_stage(stage)
    ref = ps.sine_reference(10.0) if reference is None else reference
    n = int(round(duration * fs))
    R = ref.sample(n, c.dt)

    # 7. Python step() == compiled simulation, sample for sample -----------------------------------
    c_sim = make_controller()
    res = ps.simulate(st, controller=c_sim, reference=ref, duration=n * c.dt, fs=fs, seed=seed)
    y = res.y[:, 0]
    c_py = make_controller()
    u_py = _run(c_py, y, R[:, 0], R[:, 1], R[:, 2])
    assert np.array_equal(u_py, res.u[:, 0]), (
        f"step() differs from the simulator at {np.count_nonzero(u_py != res.u[:, 0])} of {n} samples "
        f"(max |du| = {np.max(np.abs(u_py - res.u[:, 0])):.3g} V)")
    assert np.array_equal(c_py.state, c_sim.state), "step() leaves another final state than the simulator"
    info["sim_u_range"] = (float(res.u.min()), float(res.u.max()))

    # 3. reset() determinism ------------------------------------------------------------------------
    c_py.reset()
    u_again = _run(c_py, y, R[:, 0], R[:, 1], R[:, 2])
    assert np.array_equal(u_again, u_py), "reset() does not reproduce the run bit for bit"
    assert np.array_equal(c_py.state, c_sim.state), "reset() run ends in another state"

    # 2. + 4. finite output within the limits for finite input --------------------------------------
    rng = np.random.default_rng(seed)
    c_r = make_controller()
    for scale in (1e-6, 1e-4, 1e-3):
        c_r.reset()
        yr = rng.uniform(-scale, scale + 1e-4, 400)
        rr = rng.uniform(0.0, 1e-4, 400)
        ur = _run(c_r, yr, rr)
        assert np.all(np.isfinite(ur)), f"non-finite output for finite random input (scale {scale:g} m)"
        assert np.all((ur >= u_min) & (ur <= u_max)), (
            f"output outside [{u_min}, {u_max}] V: min {ur.min():.6g}, max {ur.max():.6g} (scale {scale:g} m)")
        # also with a jump of the measurement and given derivatives
        ur = _run(c_r, np.r_[yr[:50], yr[:50] + 5e-5], np.r_[rr[:50], rr[:50]], np.zeros(100), np.zeros(100))
        assert np.all(np.isfinite(ur)) and np.all((ur >= u_min) & (ur <= u_max)), "bad output after a measurement jump"
    assert np.all((u_py >= u_min) & (u_py <= u_max)), "closed-loop output outside the limits"

    # 5. non-finite measurement: hold the last output, state untouched ------------------------------
    c_n = make_controller()
    first = c_n.step(math.nan, R[0, 0], R[0, 1], R[0, 2])
    assert math.isfinite(first) and u_min <= first <= u_max, f"first-sample safe output {first!r} is not a valid voltage"
    assert np.array_equal(c_n.state, c_n.kernel.state0), "a non-finite first sample changed the state"
    j = n // 2
    for bad in (math.nan, math.inf, -math.inf):
        c_n.reset()
        out = []
        for k in range(n):
            if k == j:
                s_before = c_n.state
                ub = c_n.step(bad, R[k, 0], R[k, 1], R[k, 2])
                assert ub == out[-1], f"y = {bad}: output {ub!r} is not the held last output {out[-1]!r}"
                assert np.array_equal(c_n.state, s_before), f"y = {bad} changed the controller state"
            out.append(c_n.step(y[k], R[k, 0], R[k, 1], R[k, 2]))
        assert np.array_equal(np.array(out), u_py), f"y = {bad}: the run does not continue as if the sample was skipped"

    # 6. derived reference derivatives ------------------------------------------------------------
    c_d = make_controller()
    u_der = _run(c_d, y, R[:, 0])
    c_z = make_controller()
    u_zero = _run(c_z, y, R[:, 0], np.zeros(n), np.zeros(n))
    k0 = 3
    err_der = float(np.max(np.abs(u_der[k0:] - u_py[k0:])))
    err_zero = float(np.max(np.abs(u_zero[k0:] - u_py[k0:])))
    span = u_max - u_min
    assert err_der <= 0.01 * span, f"with derived derivatives the output differs by {err_der:.3g} V (> 1 % of the range)"
    assert err_der <= 0.5 * err_zero or err_zero < 1e-9 * span, (
        f"derived derivatives ({err_der:.3g} V off) are not better than zero derivatives ({err_zero:.3g} V off)")
    info["derived_derivative_error_V"] = err_der
    info["zero_derivative_error_V"] = err_zero
    return info
