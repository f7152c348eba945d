"""One BLAS thread for the package's small linear-algebra problems (piezostage._threads): inside an
estimator's fit and a study, the previous limit restored after; the CLI sets the environment only where
the user has not."""

import numpy as np
import pytest

threadpoolctl = pytest.importorskip("threadpoolctl")

from piezostage._threads import BLAS_ENV, default_blas_env  # noqa: E402
from piezostage.identification import LinearEstimator  # noqa: E402


def _blas_threads():
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


def test_a_fit_runs_on_one_blas_thread_and_restores_the_limit(monkeypatch):
    if not _blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can see")
    seen = []
    orig = LinearEstimator._fit

    def spy(self, *args, **kwargs):
        seen.append(_blas_threads())
        return orig(self, *args, **kwargs)

    monkeypatch.setattr(LinearEstimator, "_fit", spy)
    t = np.arange(4000) / 1e4
    u = 2.0 + np.sin(2 * np.pi * 5 * t)
    y = 1e-6 * u + 1e-9 * np.cos(2 * np.pi * 7 * t)
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        LinearEstimator(dynamics="quasi-static").fit(u, y, dt=1e-4)
        after = _blas_threads()
    assert seen and all(n == 1 for n in seen[0]), seen
    assert after == before and all(n == 2 for n in before), (before, after)


def test_the_cli_sets_one_blas_thread_unless_the_user_chose():
    env = {}
    default_blas_env(env)
    assert env == {name: "1" for name in BLAS_ENV}
    env = {"OPENBLAS_NUM_THREADS": "4"}
    default_blas_env(env)
    assert env["OPENBLAS_NUM_THREADS"] == "4" and all(env[n] == "1" for n in BLAS_ENV if n != "OPENBLAS_NUM_THREADS")


def test_the_study_runs_on_one_blas_thread(monkeypatch, tmp_path):
    from piezostage.experiments import runner
    from piezostage.experiments.config import parse_config

    if not _blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can see")
    seen = []
    monkeypatch.setattr(runner, "_run_study", lambda *a, **k: seen.append(_blas_threads()))
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        runner.run_study(parse_config({"experiment": [{"name": "multi", "reference": {"kind": "multi"}, "duration_s": 0.06,
                                                        "window_s": 0.03}]}),
                         tmp_path / "out")
        assert all(n == 2 for n in _blas_threads())
    assert seen and all(n == 1 for n in seen[0]), seen
