"""Monte Carlo robustness of one controller: N true plants drawn around the nominal model."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import io as pio
from .._validation import real
from ..errors import ParameterError
from ..models.params import StageParams
from ..simulation.results import _ro
from ._study import (
    check_controller,
    param_columns,
    run_study,
    settings,
    summarise,
    table_text,
)
from ._work import METRIC_UNITS, METRICS, PARAM_ORDER, STATUS_NAMES

__all__ = ["monte_carlo", "MonteCarloResult", "DEFAULT_TOLERANCE"]

#: the default accuracy a plant must reach: e_max within 10 per mille (1 %) of the reference range
DEFAULT_TOLERANCE = 10.0


@dataclass(frozen=True)
class MonteCarloResult:
    """The draws of a Monte Carlo study and their metrics (arrays of shape (n_draws,), in draw order).

    * ``draw`` (n,) draw indices b; the plant of draw b is fixed by (seed, b)
    * ``params`` field -> (n,) true value of every StageParams field [SI, units in ``PARAM_UNITS``]
    * ``metrics`` name -> (n,) per draw over the evaluation window: ``e_rms_permille``,
      ``e_max_permille`` [per mille of the reference range], ``e_rms_nm``, ``e_max_nm`` [nm],
      ``sat_frac`` [-] (share of the window's samples at a voltage limit), ``du_std_mV`` [mV] (std of
      the voltage increments); NaN for a draw that did not run to the end
    * ``status`` (n,) "ok", "diverged", "nonfinite_state", "nonfinite_control" or "unresolved" (the
      RK4 step cannot resolve the draw's dynamics: raise ``substeps``); ``fail_step`` (n,) the
      sample at which a draw failed (-1 if it did not); ``trip_step`` (n,) the sample at which the
      controller's supervisor tripped (-1 if it did not; ``tripped``, counted in the summary's ``n_tripped``)
    * ``spec`` the study settings (JSON-ready, as stored in the study folder's spec.json)
    * ``tolerance`` [per mille]: :meth:`summary` gives the probability that a plant misses it (its
      ``e_max_permille`` above it, or its run failed) next to the probability that a run fails
    """

    draw: np.ndarray
    params: dict
    metrics: dict
    status: np.ndarray
    fail_step: np.ndarray
    spec: dict = field(repr=False)
    trip_step: np.ndarray | None = None
    tolerance: float = DEFAULT_TOLERANCE
    """the accuracy a plant must reach [per mille of the reference range, on ``e_max_permille``]"""

    def __post_init__(self):
        if self.trip_step is None:
            object.__setattr__(self, "trip_step", np.full(np.shape(self.draw), -1, dtype=np.int64))
        object.__setattr__(self, "tolerance", real("tolerance", self.tolerance, positive=True))
        for name in ("draw", "status", "fail_step", "trip_step"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        object.__setattr__(self, "params", {k: _ro(v) for k, v in self.params.items()})
        object.__setattr__(self, "metrics", {k: _ro(v) for k, v in self.metrics.items()})

    @classmethod
    def _from_arrays(cls, arr: dict, spec: dict, tolerance: float = DEFAULT_TOLERANCE) -> MonteCarloResult:
        return cls(draw=arr["draw"], params={k: arr["params"][:, i] for i, k in enumerate(PARAM_ORDER)},
                   metrics={k: arr[k] for k in METRICS},
                   status=np.array([STATUS_NAMES.get(int(c), str(int(c))) for c in arr["status"]]),
                   fail_step=arr["fail_step"], spec=spec, trip_step=arr.get("trip_step"), tolerance=tolerance)

    @property
    def n_draws(self) -> int:
        return int(self.draw.shape[0])

    @property
    def ok(self) -> np.ndarray:
        """(n,) True for the draws that ran to the end"""
        return self.status == "ok"

    @property
    def tripped(self) -> np.ndarray:
        """(n,) True for the draws whose controller supervisor tripped (the safe action took over)"""
        return self.trip_step >= 0

    @property
    def uncertain_fields(self) -> tuple[str, ...]:
        return tuple(self.spec["uncertainty"]["spreads"])

    def summary(self) -> dict:
        """mean, sem, std, min, quantiles q05/q50/q95/q99, max and worst draw of every metric over the
        draws that ran to the end, the number of failed draws (by status) and a 95 % Clopper-Pearson
        interval of the failure probability; under ``"tolerance"`` the probability (and its 95 %
        Clopper-Pearson interval) that a plant misses :attr:`tolerance`"""
        out = summarise(self.metrics, self.status, self.draw, trip_step=self.trip_step, tolerance=self.tolerance)
        out["metric_units"] = {k: METRIC_UNITS[k] for k in METRICS}
        return out

    def plant(self, draw: int) -> StageParams:
        """the true plant of draw index ``draw`` (as simulated)"""
        hits = np.flatnonzero(self.draw == draw)
        if hits.size == 0:
            raise ParameterError(f"draw {draw!r} is not in this study (draws {int(self.draw[0])}..{int(self.draw[-1])})")
        return StageParams.from_dict({k: float(v[hits[0]]) for k, v in self.params.items()})

    def worst(self, metric: str = "e_max_permille") -> int:
        """the draw index with the largest ``metric`` among the draws that ran to the end"""
        if metric not in METRICS:
            raise ParameterError(f"metric must be one of {', '.join(METRICS)}; got {metric!r}")
        ok = self.ok
        if not ok.any():
            raise ParameterError("no draw ran to the end: there is no worst case to report")
        return int(self.draw[ok][int(np.argmax(self.metrics[metric][ok]))])

    def columns(self) -> dict:
        """the draws.csv columns: draw, status, fail_step, the uncertain parameters with units
        (e.g. ``m_kg``, ``k_N_per_m``) and the metrics"""
        cols = {"draw": self.draw, "status": self.status, "fail_step": self.fail_step, "trip_step": self.trip_step}
        params = np.column_stack([self.params[k] for k in PARAM_ORDER])
        cols.update(param_columns(params, self.uncertain_fields))
        cols.update(self.metrics)
        return cols

    def to_csv(self, path):
        """write one row per draw (see :meth:`columns`), atomically; a failed draw's metrics read ``nan``

        ``path``: the file written.
        """
        return pio.atomic_write_text(path, table_text(self.columns()))

    def to_json(self, path):
        """write the spec and the summary as JSON, atomically

        ``path``: the file written.
        """
        return pio.write_json(path, {"spec": self.spec, "summary": self.summary()})


def monte_carlo(controller, uncertainty, *, reference, duration: float, draws: int = 100, seed: int = 0,
                plant=None, axis: str = "x", realism=None, fs: float | None = None, substeps: int | None = None,
                window: float | None = None, chunk_draws: int = 32, backend="local", workers: int | None = None,
                threads: int | None = None, out=None, resume: bool = False, overwrite: bool = False,
                progress=None, tolerance: float = DEFAULT_TOLERANCE) -> MonteCarloResult:
    """Run ``controller`` on ``draws`` true plants drawn around the nominal model.

    Parameters
    ----------
    controller : KernelController
        the controller under test, designed from the nominal model (e.g. ``AISMC(design_aismc(twin))``);
        it runs on every draw unchanged.
    uncertainty : Uncertainty, dict or str
        relative spreads of StageParams fields (:class:`Uncertainty`; a dict ``{"m": 0.1}`` or text
        ``"m=0.1,k=0.05:uniform"`` is converted).
    reference : Signal, number or array
        reference [m] (a Signal is sampled once, with its exact derivatives).
    duration : float
        simulated time per draw [s].
    draws, seed : int
        number of draws (indices 0 .. draws-1) and the seed; the plant and the sensor noise of draw b
        depend on (seed, b) only.
    plant : Stage or StageParams, optional
        default ``digital_twin()``. A Stage: the draws are spread around its nominal parameters of
        ``axis`` and simulated with its realism (noise, quantisation, delay, lags, 2nd mode, creep;
        its fixed mismatch is dropped, the uncertainty replaces it; cross-coupling is not
        simulated). StageParams: the nominal model, simulated with ``realism`` (default ideal).
    realism : Realism, optional
        overrides the realism of the simulated plants.
    fs : float, optional
        sampling rate [Hz], default the controller's; ``substeps`` RK4 steps per period (default 10).
    window : float, optional
        evaluation window [s] at the end of the run (default the last half).
    chunk_draws : int
        draws per task (the unit that is stored and distributed).
    backend : "local", dask.distributed.Client or str
        "local" runs in this process (``workers`` None or 1; numba threads inside the batch, ``threads``
        of them if given) or in a pool of ``workers`` processes; a Client or a scheduler address
        (``"tcp://host:8786"``) runs one Dask task per chunk.
    out : path, optional
        study folder: spec.json, one file per completed chunk (written atomically), then draws.csv
        and summary.json. ``resume=True`` skips the chunks already there (the stored spec must match,
        else :class:`ConfigError`); ``overwrite=True`` starts again; an existing study without
        either is an error.
    progress : callable, optional
        ``progress(done_draws, total_draws)``, called as chunks complete.
    tolerance : float
        the accuracy a plant must reach [per mille of the reference range, on ``e_max_permille``;
        default 10]: the summary tells the probability of missing it from that of a failed run. It
        does not change the draws (a study may be resumed with another tolerance).
    """
    tolerance = real("tolerance", tolerance, positive=True)
    s = settings(plant=plant, axis=axis, uncertainty=uncertainty, realism=realism, reference=reference,
                 duration=duration, fs=_fs_of(controller, fs), substeps=substeps, draws=draws, seed=seed,
                 window=window, chunk_draws=chunk_draws, threads=threads)
    ctrl = check_controller("controller", controller, s.fs)
    from ._study import _normalise, controller_record, study_lock

    with study_lock(out):
        (arr,) = run_study("monte_carlo", s, [ctrl], {}, out=out, resume=resume, overwrite=overwrite, backend=backend,
                           workers=workers, progress=progress)
        spec = _normalise({"kind": "monte_carlo", **s.spec(), "controller": controller_record(ctrl)})
        res = MonteCarloResult._from_arrays(arr, spec, tolerance)
        if out is not None:
            from pathlib import Path

            res.to_csv(Path(out) / "draws.csv")
            res.to_json(Path(out) / "summary.json")
    return res


def _fs_of(controller, fs):
    if fs is not None:
        return fs
    dt = getattr(controller, "dt", None)
    if dt is None:
        raise ParameterError(f"controller must be a piezostage controller (KernelController), got "
                             f"{type(controller).__name__}")
    return 1.0 / dt
