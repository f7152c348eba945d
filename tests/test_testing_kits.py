"""The shipped conformance kits (``piezostage.testing``): every built-in estimator and observer passes
them, and each kit catches a deliberately broken implementation (a kit that cannot fail is no kit)."""

import inspect

import numpy as np
import pytest

import piezostage as ps
from piezostage.identification import HFMEstimator, LinearEstimator, PrandtlIshlinskiiEstimator
from piezostage.observers import HGO, DualObserver, LevantDifferentiator
from piezostage.testing import check_estimator, check_observer, kit_record

FAST = dict(n_global=6, n_starts=1, max_nfev=60, max_dead_time=2e-4)


@pytest.fixture(scope="module")
def record():
    return kit_record(0.1)


@pytest.mark.parametrize("make", [
    lambda: HFMEstimator(dynamics="full", **FAST),
    lambda: LinearEstimator(dynamics="full", **FAST),
], ids=["hfm", "linear"])
def test_builtin_estimators_pass(make, record):
    info = check_estimator(make, *record, min_score=95.0 if make().family == "hfm" else 50.0)
    assert info["score"] > 50.0


def test_quasi_static_estimator_passes():
    u, y, dt = kit_record(1.0, fs=2000.0, excitation="sine")
    info = check_estimator(lambda: PrandtlIshlinskiiEstimator(n_operators=8), u, y, dt, min_score=90.0)
    assert info["score"] > 90.0


class _ForgetfulFit(LinearEstimator):
    """fit() returns a new object instead of self"""

    def fit(self, u, y, *, dt):
        super().fit(u, y, dt=dt)
        return LinearEstimator(**self.get_params())


class _RenamedOption(LinearEstimator):
    """__init__ does not store an option unchanged"""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.seed = self.seed + 1

    __init__.__signature__ = inspect.signature(LinearEstimator.__init__)


class _Unseeded(LinearEstimator):
    """the fit depends on a global random state"""

    _calls = [0]

    def fit(self, u, y, *, dt):
        type(self)._calls[0] += 1
        out = super().fit(u, y * (1.0 + 1e-6 * type(self)._calls[0]), dt=dt)
        return out


@pytest.mark.parametrize("broken, message", [
    (_ForgetfulFit, "fit() must return self"),
    (_RenamedOption, "unchanged"),
    (_Unseeded, "different models"),
])
def test_estimator_kit_catches_broken_estimators(broken, message, record):
    with pytest.raises(AssertionError, match=message.replace("(", r"\(").replace(")", r"\)")):
        check_estimator(lambda: broken(dynamics="full", **FAST), *record, min_score=0.0)


@pytest.mark.parametrize("make", [
    lambda: HGO(2 * np.pi * 1500.0, 5e-5),
    lambda: HGO(2 * np.pi * 1500.0, 5e-5, method="alpha-beta"),
    lambda: LevantDifferentiator(L=1.5, dt=5e-5),
], ids=["hgo-euler", "hgo-alpha-beta", "levant"])
def test_velocity_observers_pass(make):
    info = check_observer(make)
    assert len(info["max_error"]) == 2


def test_dual_observer_passes():
    p = ps.digital_twin().nominal_params("x")
    dt = 5e-5
    t = np.arange(2000) * dt
    v = 1e-3 * np.cos(2 * np.pi * 20.0 * t)
    s = np.zeros_like(t)
    info = check_observer(lambda: DualObserver(p, l0=1.0, l1=1.0, dt=dt), (v, s))
    assert info == {}
    # with s = 0 both copies follow the same friction dynamics: z0 == z1 within the bound
    z = DualObserver(p, l0=1.0, l1=1.0, dt=dt).run(v, s)
    assert np.array_equal(z[:, 0], z[:, 1]) and np.max(np.abs(z)) <= 1.5 * p.z_sat


class _LeakyState(HGO):
    """`state` hands out the internal array"""

    @property
    def state(self):
        return self._s


class _SlowHGO(HGO):
    """a velocity observer whose pole is far too slow to track a 50 Hz sine"""

    def __init__(self, p_o, dt, **kw):
        super().__init__(p_o / 100.0, dt, **kw)


@pytest.mark.parametrize("broken, message", [(_LeakyState, "copy|changed the observer"), (_SlowHGO, "off by")])
def test_observer_kit_catches_broken_observers(broken, message):
    with pytest.raises(AssertionError, match=message):
        check_observer(lambda: broken(2 * np.pi * 1500.0, 5e-5))
