"""Conformance kit for observers and differentiators: objects with ``reset()``, a ``state``
property, ``update(*sample) -> tuple`` and ``run(*arrays) -> (n, k)`` (the built-in :class:`HGO`,
:class:`LevantDifferentiator` and :class:`DualObserver` follow it).

Checks:
1. ``run(*inputs)`` equals a loop of ``update`` sample by sample, bit for bit, and both leave the
   same state;
2. ``reset()`` reproduces the run bit for bit;
3. ``state`` is a copy: writing into it does not change the observer;
4. the output is finite for finite input;
5. a non-finite input (nan, inf) is refused with a :class:`~piezostage.errors.PiezostageError`
   and leaves the state untouched;
6. accuracy, when ``truth`` is given: after ``settle`` samples, the estimates stay within ``tol``
   of it (each column its own tolerance).

With no ``inputs``, a single-input observer (``update(y)``, the velocity observers) gets a 50 Hz
sine of 10 um amplitude at its own ``dt``, and ``truth`` its position and velocity: a velocity
observer must track the position to 5 % of the amplitude and the velocity to 10 % of its peak
after 20 ms.
"""

from __future__ import annotations

import inspect

import numpy as np

from ..errors import PiezostageError

__all__ = ["check_observer"]


def _default_inputs(obs):
    dt = float(obs.dt)
    t = np.arange(int(round(0.06 / dt))) * dt
    a, w = 10e-6, 2 * np.pi * 50.0
    y = 20e-6 + a * np.sin(w * t)
    truth = np.column_stack([y, a * w * np.cos(w * t)])
    tol = (0.05 * a, 0.10 * a * w)
    return (y,), truth, tol, int(round(0.02 / dt))


def check_observer(make_observer, inputs=None, *, truth=None, tol=None, settle: int = 0) -> dict:
    """run every conformance check (module docstring) on observers from ``make_observer``, a
    callable returning a fresh observer each call, fed the sample arrays ``inputs`` (one array
    per argument of ``update``; default: a sine for a single-input observer). ``truth`` (n, k):
    the values the estimates must approach, within ``tol`` (one tolerance per column) after
    ``settle`` samples. Returns the largest error per column after ``settle`` (when checked)."""
    obs = make_observer()
    n_args = len([p for p in inspect.signature(obs.update).parameters.values()
                  if p.default is inspect.Parameter.empty])
    if inputs is None:
        if n_args != 1:
            raise TypeError(f"{type(obs).__name__}.update takes {n_args} inputs: give `inputs`")
        inputs, truth, tol, settle = _default_inputs(obs)
    inputs = tuple(np.asarray(a, float) for a in inputs)
    assert len(inputs) == n_args, f"update() takes {n_args} inputs, {len(inputs)} arrays given"
    n = inputs[0].shape[0]
    info: dict = {}
    # 1. run == loop of update -------------------------------------------------------------------
    out = np.asarray(obs.run(*inputs))
    assert out.ndim == 2 and out.shape[0] == n, f"run() must return (n, k) estimates, got shape {out.shape}"
    s_run = obs.state
    loop_obs = make_observer()
    loop = np.array([loop_obs.update(*(float(a[k]) for a in inputs)) for k in range(n)])
    assert np.array_equal(loop, out), (
        f"update() sample by sample differs from run() at {int(np.count_nonzero(np.any(loop != out, axis=1)))} samples")
    assert np.array_equal(loop_obs.state, s_run), "update() and run() leave different states"
    # 2. reset ------------------------------------------------------------------------------------
    obs.reset()
    again = np.asarray(obs.run(*inputs))
    assert np.array_equal(again, out), "reset() does not reproduce the run bit for bit"
    # 3. state is a copy -----------------------------------------------------------------------
    st = obs.state
    st[...] = 123.0
    assert np.array_equal(obs.state, s_run), "writing into `state` changed the observer"
    # 4. finite -------------------------------------------------------------------------------
    assert np.all(np.isfinite(out)), "non-finite estimates for finite input"
    # 5. non-finite input refused, state untouched ------------------------------------------------
    for bad in (np.nan, np.inf):
        before = obs.state
        sample = [float(a[0]) for a in inputs]
        sample[0] = bad
        try:
            obs.update(*sample)
        except PiezostageError:
            pass
        except Exception as exc:  # noqa: BLE001
            raise AssertionError(f"update({bad}) raised {type(exc).__name__}, not a PiezostageError") from exc
        else:
            raise AssertionError(f"update() accepted a non-finite input ({bad})")
        assert np.array_equal(obs.state, before), f"a refused input ({bad}) changed the state"
    # 6. accuracy ---------------------------------------------------------------------------------
    if truth is not None:
        truth = np.asarray(truth, float)
        assert truth.shape[0] == n, f"truth has {truth.shape[0]} rows, the inputs {n}"
        k = truth.shape[1]
        err = np.max(np.abs(out[settle:, :k] - truth[settle:]), axis=0)
        tol = np.broadcast_to(np.asarray(tol, float), (k,))
        for j in range(k):
            assert err[j] <= tol[j], f"estimate {j} is off by {err[j]:.3g} after {settle} samples (tolerance {tol[j]:.3g})"
        info["max_error"] = tuple(float(e) for e in err)
    return info
