"""One BLAS thread for piezostage's own linear algebra.

The package's linear algebra is many small problems (least squares of a few columns in the
identification fits, Riccati equations and state-space evaluations of 2-10 states in the designs
and the loop analysis). Multi-threaded OpenBLAS (numpy's and scipy's wheels) slows these down: on
the 2-core test machine the identification fit of the study took 5.8 s with OpenBLAS's default
threads and 1.2 s with one (`benchmarks/RESULTS.md`, fast study). One thread also makes the last
bits of those results independent of the machine's core count. The work that is parallel
(``reproduce --jobs``, batches of draws) is split over processes and numba threads instead.

- :func:`one_blas_thread`: a context manager (threadpoolctl) for the library's entry points
  (``Estimator.fit``, ``run_study``), restored on exit;
- :func:`limit_blas_threads`: the same for the rest of a process the package owns (a study worker);
- :data:`BLAS_ENV`: the environment variables the command-line interface sets (unless the user
  set them), before numpy is loaded, so its subprocesses get one thread too.
"""

from __future__ import annotations

import os
from contextlib import contextmanager

__all__ = ["one_blas_thread", "limit_blas_threads", "BLAS_ENV", "default_blas_env"]

#: the BLAS libraries' thread-count variables (OpenBLAS of the numpy/scipy wheels, MKL of conda's)
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def default_blas_env(environ=None) -> None:
    """set :data:`BLAS_ENV` to 1 in ``environ`` (default ``os.environ``) where the user has not set them"""
    environ = os.environ if environ is None else environ
    for name in BLAS_ENV:
        environ.setdefault(name, "1")


@contextmanager
def one_blas_thread():
    """run the block with one BLAS thread (the previous limits restored after it)"""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def limit_blas_threads() -> None:
    """one BLAS thread for the rest of this process"""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
