"""Records longer than max_samples (issue 9 item 5): decimated where the model allows it and said so,
refused with a message otherwise."""

import numpy as np
import pytest

from piezostage.errors import IdentificationError
from piezostage.identification import LinearEstimator, PrandtlIshlinskiiEstimator
from piezostage.models.hysteresis import PrandtlIshlinskii


def _slow_record(n=6000, fs=2000.0, f=2.0):
    t = np.arange(n) / fs
    u = 2.5 - 2.5 * np.cos(2 * np.pi * f * t)
    pi = PrandtlIshlinskii.from_arrays(2e-6, [1e-6, 0.5e-6, 0.25e-6], [0.5, 1.0, 2.0])
    y = pi.simulate(u) + 1e-9 * np.random.default_rng(0).standard_normal(n)
    return u, y, 1 / fs


def test_a_long_quasi_static_record_is_decimated_and_says_so():
    u, y, dt = _slow_record()
    est = PrandtlIshlinskiiEstimator(n_operators=3, max_samples=1000).fit(u, y, dt=dt)
    dec = est.model_.provenance["decimation"]
    assert dec["factor"] == 6 and dec["n_samples_fitted"] == 1000
    assert "decimated by 6" in dec["statement"]
    assert est.model_.provenance["n_samples"] == u.size
    assert est.y_fit_.shape == y.shape  # the prediction covers the whole record at its own rate
    full = PrandtlIshlinskiiEstimator(n_operators=3).fit(u, y, dt=dt)
    assert "decimation" not in full.model_.provenance
    # the decimated fit predicts the full-rate record about as well as the full fit
    e_dec = np.sqrt(np.mean((est.predict(u, dt=dt) - y) ** 2))
    e_full = np.sqrt(np.mean((full.predict(u, dt=dt) - y) ** 2))
    assert e_dec <= 1.5 * e_full + 2e-9


def test_full_dynamics_on_a_long_record_is_refused():
    u, y, dt = _slow_record()
    with pytest.raises(IdentificationError, match="full-dynamics model needs the record's own rate"):
        LinearEstimator(dynamics="full", max_samples=1000).fit(u, y, dt=dt)


def test_decimation_that_would_cut_the_input_band_is_refused():
    u, y, dt = _slow_record(f=150.0)  # 150 Hz at 2 kHz: decimating by 6 leaves a 167 Hz Nyquist rate
    with pytest.raises(IdentificationError, match="would cut its input's band"):
        LinearEstimator(dynamics="quasi-static", max_samples=1000).fit(u, y, dt=dt)
