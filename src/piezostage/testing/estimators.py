"""Conformance kit for identification estimators (scikit-learn's ``check_estimator`` conventions
as piezostage states them in :mod:`piezostage.identification.base`).

Checks:
1. ``get_params()`` returns exactly the ``__init__`` options, stored unchanged (a clone
   ``type(est)(**est.get_params())`` has the same options);
2. an unfitted estimator refuses ``predict`` with an :class:`~piezostage.errors.IdentificationError`;
3. ``fit(u, y, dt=...)`` returns ``self``, sets ``model_`` and ``params_`` (learned attributes end
   in ``_``) and leaves the options untouched;
4. seeded determinism: two fresh clones fitted on the same record give identical models and
   bit-identical predictions;
5. ``predict(u)`` is a finite array of ``u``'s length; ``score`` on the training record is finite,
   at most 100 and at least ``min_score``;
6. a refit on other data gives the same model as a fresh fit on that data (no memory of the
   first fit);
7. bad input is refused with a :class:`~piezostage.errors.PiezostageError` whose message names
   the argument: a NaN in ``u``, ``u`` and ``y`` of different lengths, ``dt`` <= 0.
"""

from __future__ import annotations

import inspect
import math

import numpy as np

from ..errors import IdentificationError, PiezostageError

__all__ = ["check_estimator", "kit_record"]


def kit_record(duration: float = 0.1, *, fs: float = 10_000.0, excitation: str = "multi", noise_rms: float = 2e-9,
               seed: int = 0):
    """(u [V], y [m], dt [s]) of an open-loop record of the ideal digital twin's X axis: the
    paper's multi-frequency excitation (``excitation="multi"``) or its 1 Hz sine (``"sine"``),
    ``duration`` [s] at ``fs`` [Hz], with white sensor noise of ``noise_rms`` [m] drawn from ``seed``"""
    import piezostage as ps

    exc = {"multi": ps.paper_multi, "sine": ps.paper_sine}[excitation]()
    st = ps.digital_twin(ideal=True, noise_rms=noise_rms)
    res = ps.simulate(st, excitation=exc, duration=duration, fs=fs, seed=seed)
    return res.u[:, 0].copy(), res.y[:, 0].copy(), 1.0 / fs


def rate_kit_record(segments, *, fs: float = 5_000.0, rate_dependent: bool = True, lag_s: float = 1e-4,
                    noise_rms: float = 2e-9, seed: int = 0):
    """(u [V], y [m], dt [s]) of a simulated actuator whose hysteresis depends on the input's rate,
    from rest: ``segments`` = ((f_hz, periods), ...), one after the other, each a sine 0.5 to 6.5 V
    at f_hz for a whole number of periods (starting and ending at its minimum), through four
    play operators whose radii grow in proportion to the rate, r_i (1 + |du/dt| / 2000 V/s) (Ang
    et al.'s rate-proportional loop width: the form the rate-dependent estimator fits, on other
    radii and weights), then a first-order lag of ``lag_s``
    [s] (the ceramic's relaxation; 0: none), plus white sensor noise ``noise_rms`` [m] drawn with
    ``seed``, sampled at ``fs`` [Hz]. ``rate_dependent=False``: fixed radii. A plain-Python loop (the
    kit's reference)."""
    dt = 1.0 / fs
    u = np.concatenate([3.5 - 3.0 * np.cos(2.0 * np.pi * f * np.arange(int(round(p * fs / f))) * dt)
                        for f, p in segments])
    r = (0.3, 0.8, 1.5, 2.5)
    w = (0.5e-6, 0.3e-6, 0.2e-6, 0.1e-6)
    s = [0.0] * 4
    x = np.empty(u.size)
    up = u[0]
    for k, uk in enumerate(u):
        g = 1.0 + (abs(uk - up) / dt / 2000.0 if rate_dependent else 0.0)
        up = uk
        acc = 0.4e-6 * uk
        for i in range(4):
            s[i] = min(max(s[i], uk - r[i] * g), uk + r[i] * g)
            acc += w[i] * s[i]
        x[k] = acc
    a = math.exp(-dt / lag_s) if lag_s > 0 else 0.0
    y = np.empty(u.size)
    yk = x[0]
    for k in range(u.size):
        yk = a * yk + (1.0 - a) * x[k]
        y[k] = yk
    y = y + np.random.default_rng(seed).normal(0.0, noise_rms, u.size)
    return u, y, dt


def _clone(est):
    return type(est)(**est.get_params())


def _model_repr(est) -> str:
    """the fitted model as canonical JSON, without the fit's wall-clock time stamp"""
    import json

    d = est.model_.to_dict()
    prov = d.get("provenance")
    if isinstance(prov, dict):
        d["provenance"] = {k: v for k, v in prov.items() if k not in ("identified", "fit_time_s", "wall_s")}
    return json.dumps(d, sort_keys=True, default=repr)


def _refuses(what: str, name: str, fn) -> None:
    try:
        fn()
    except PiezostageError as exc:
        assert name in str(exc), f"{what}: the error does not name {name!r}: {exc}"
        return
    except Exception as exc:  # noqa: BLE001 - the kit reports any other exception type as a failure
        raise AssertionError(f"{what}: raised {type(exc).__name__} ({exc}), not a PiezostageError") from exc
    raise AssertionError(f"{what}: accepted silently")


def check_estimator(make_estimator, u=None, y=None, dt: float | None = None, *, u_other=None, y_other=None,
                    min_score: float = 90.0) -> dict:
    """run every conformance check (module docstring) on estimators from ``make_estimator``, a
    callable returning a fresh, unfitted estimator each call, fitted on the record ``u``, ``y``
    [input unit, m] sampled every ``dt`` [s] (default :func:`kit_record`) and refitted on
    ``u_other``, ``y_other`` (default: the same input with fresh measurement noise of 0.1 % of
    the output's spread); ``min_score`` is the least fit
    percentage accepted on the training record. Returns the measured scores."""
    if u is None:
        u, y, dt = kit_record()
    u, y = np.asarray(u, float), np.asarray(y, float)
    if u_other is None:  # the same input with fresh measurement noise
        noise = 1e-3 * float(np.std(y)) * np.random.default_rng(12345).standard_normal(y.size)
        u_other, y_other = u, y + noise
    info: dict = {}
    est = make_estimator()
    # 1. options ------------------------------------------------------------------------------------
    sig = inspect.signature(type(est).__init__)
    varargs = [p.name for p in sig.parameters.values() if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    assert not varargs, f"__init__ must list its options explicitly, not through *{'/**'.join(varargs)}"
    params = est.get_params()
    names = [p for p in sig.parameters if p != "self"]
    assert sorted(params) == sorted(names), f"get_params() keys {sorted(params)} differ from __init__'s {sorted(names)}"
    cloned = _clone(est).get_params()
    for k, v in params.items():
        w = cloned[k]
        assert w is v or (type(w) is type(v) and w == v), \
            f"__init__ does not store option {k!r} unchanged: given {v!r}, stored {w!r}"
    # 2. not fitted ---------------------------------------------------------------------------------
    try:
        est.predict(u)
    except IdentificationError:
        pass
    except Exception as exc:  # noqa: BLE001
        raise AssertionError(f"predict() before fit() raised {type(exc).__name__}, not IdentificationError") from exc
    else:
        raise AssertionError("predict() before fit() did not raise")
    # 3. fit returns self, learned attributes, options untouched -----------------------------------
    before = {k: repr(v) for k, v in est.get_params().items()}
    out = est.fit(u, y, dt=dt)
    assert out is est, f"fit() must return self, returned {type(out).__name__}"
    for attr in ("model_", "params_"):
        assert hasattr(est, attr), f"fit() did not set {attr}"
    assert {k: repr(v) for k, v in est.get_params().items()} == before, "fit() changed the estimator's options"
    # 5. prediction and score ---------------------------------------------------------------------
    pred = est.predict(u)
    assert isinstance(pred, np.ndarray) and pred.shape == u.shape, \
        f"predict() must return an array of shape {u.shape}, got {getattr(pred, 'shape', type(pred))}"
    assert np.all(np.isfinite(pred)), "predict() returned non-finite values"
    score = est.score(u, y)
    assert math.isfinite(score) and score <= 100.0, f"score {score!r} is not a finite fit percentage"
    assert score >= min_score, f"score on the training record {score:.2f} % < {min_score} %"
    info["score"] = score
    # 4. seeded determinism ---------------------------------------------------------------------
    twin = _clone(est).fit(u, y, dt=dt)
    assert _model_repr(twin) == _model_repr(est), "two fits of the same record give different models"
    assert np.array_equal(twin.predict(u), pred), "two fits of the same record predict differently"
    # 6. refit has no memory -----------------------------------------------------------------------
    fresh = make_estimator().fit(u_other, y_other, dt=dt)
    est.fit(u_other, y_other, dt=dt)
    assert _model_repr(est) == _model_repr(fresh), "a refit on other data differs from a fresh fit on it"
    info["score_other"] = est.score(u_other, y_other)
    # 7. bad input --------------------------------------------------------------------------------
    bad = u.copy()
    bad[len(bad) // 2] = np.nan
    _refuses("a NaN in u", "u", lambda: make_estimator().fit(bad, y, dt=dt))
    _refuses("u and y of different lengths", "y", lambda: make_estimator().fit(u, y[:-1], dt=dt))
    _refuses("dt = 0", "dt", lambda: make_estimator().fit(u, y, dt=0.0))
    return info
