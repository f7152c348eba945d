"""The unit of work of every study: one chunk of draws of one controller, run with ``simulate_batch``.

A :class:`Chunk` is self-contained and picklable (plain numbers, frozen parameter objects and the
controller), so the same function runs in-process, in a process pool or on a Dask worker. The
plant and the noise of draw b come from ``(seed, b)`` only, so a chunk gives the same numbers for
its draws whatever the chunking or the backend.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..simulation.metrics import error_stats_of
from ..models._kernels import pack_plant
from ..models.params import StageParams
from ..models.twin import Realism
from ..simulation import _kernels
from ..simulation.engine import check_rate, simulate_batch
from .uncertainty import Uncertainty

__all__ = ["Chunk", "run_chunk", "METRICS", "METRIC_UNITS", "STATUS_NAMES", "PARAM_ORDER", "UNRESOLVED"]

#: per-draw metrics, in this order, with their units
METRICS = ("e_rms_permille", "e_max_permille", "e_rms_nm", "e_max_nm", "sat_frac", "du_std_mV")
METRIC_UNITS = {"e_rms_permille": "per mille of the reference range", "e_max_permille": "per mille of the reference range",
                "e_rms_nm": "nm", "e_max_nm": "nm", "sat_frac": "fraction of the window's samples at a voltage limit",
                "du_std_mV": "mV (std of the voltage increments)"}
#: status code of a draw whose fastest dynamics the RK4 step cannot resolve (not simulated)
UNRESOLVED = 10
STATUS_NAMES = {_kernels.OK: "ok", _kernels.NONFINITE_CONTROL: "nonfinite_control",
                _kernels.NONFINITE_STATE: "nonfinite_state", _kernels.DIVERGED: "diverged",
                UNRESOLVED: "unresolved"}
#: the StageParams values stored per draw (StageParams.to_dict order) [SI]
PARAM_ORDER = tuple(StageParams().to_dict())
#: a voltage within this of a limit counts as saturated [V] (as simulation.metrics)
SAT_TOL = 1e-4


@dataclass(frozen=True)
class Chunk:
    """draws ``lo .. hi-1`` of grid point ``point``: everything a worker needs (SI units)"""

    point: int
    lo: int
    hi: int
    controller: object
    nominal: StageParams
    uncertainty: Uncertainty
    realism: Realism
    seed: int
    duration: float
    fs: float
    substeps: int
    w0: int
    """first sample of the evaluation window"""
    span: float
    """reference range over the window [m]"""
    threads: int | None = None
    """numba threads inside the batch (None: numba's default)"""


@contextmanager
def _numba_threads(n):
    if n is None:
        yield
        return
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


def run_chunk(chunk: Chunk, R: np.ndarray) -> dict[str, np.ndarray]:
    """simulate the chunk's draws against the sampled reference ``R`` (n_steps, 3) [m, m/s, m/s^2];
    returns per-draw arrays: ``draw``, ``status``, ``fail_step``, ``trip_step`` (the sample of the
    controller supervisor's trip, -1 = none), ``params`` (n, len(PARAM_ORDER)) and
    every entry of :data:`METRICS` (NaN for a draw that did not run to the end)"""
    draws = np.arange(chunk.lo, chunk.hi, dtype=np.int64)
    n = draws.size
    plants = [chunk.uncertainty.draw(chunk.nominal, chunk.seed, int(b)) for b in draws]
    out = {"draw": draws, "status": np.zeros(n, dtype=np.int64), "fail_step": np.full(n, -1, dtype=np.int64),
           "trip_step": np.full(n, -1, dtype=np.int64),
           "params": np.array([[p.to_dict()[k] for k in PARAM_ORDER] for p in plants], dtype=float)}
    for name in METRICS:
        out[name] = np.full(n, np.nan)
    ok = []
    for j, p in enumerate(plants):
        try:
            check_rate(chunk.fs, chunk.substeps, [pack_plant(p, chunk.realism)])
        except ParameterError:
            out["status"][j] = UNRESOLVED
            continue
        ok.append(j)
    if not ok:
        return out
    with _numba_threads(chunk.threads):
        # each simulated draw keeps its own noise stream: batch them in runs of consecutive draws
        for run in _consecutive(ok):
            # metrics only: streamed in the kernel, no trajectory is stored
            res = simulate_batch([plants[j] for j in run], chunk.controller, reference=R, duration=chunk.duration,
                                 fs=chunk.fs, substeps=chunk.substeps, realism=chunk.realism, seed=chunk.seed,
                                 raise_on_failure=False, first_draw=int(draws[run[0]]), record="metrics",
                                 window=chunk.w0 / chunk.fs, sat_tol=SAT_TOL)
            for i, j in enumerate(run):
                _metrics_into(out, j, res, i, chunk)
    return out


def _consecutive(idx):
    runs, cur = [], [idx[0]]
    for j in idx[1:]:
        if j == cur[-1] + 1:
            cur.append(j)
        else:
            runs.append(cur)
            cur = [j]
    runs.append(cur)
    return runs


def _metrics_into(out, j, res, i, chunk: Chunk) -> None:
    code = int(res.status[0, i])
    out["status"][j] = code
    if res.tripped[i]:
        out["trip_step"][j] = int(res.trip[1, i])
    if code != _kernels.OK:
        out["fail_step"][j] = int(res.status[1, i])
        return
    m = {k: float(v[i]) for k, v in res.metrics.items()}
    for name, value in error_stats_of(m["e_rms"], m["e_max"], chunk.span).items():
        out[name][j] = value
    out["sat_frac"][j] = m["sat_frac"]
    out["du_std_mV"][j] = m["du_std"] * 1e3
