"""The machinery shared by :func:`monte_carlo` and :func:`sweep`: validation of the run settings,
the study folder (spec, completed chunks, resume) and the loop over the backend.

A study folder holds ``spec.json`` (everything the numbers depend on) and ``chunks/`` with one NPZ
file per completed chunk, each written atomically as soon as it completes; an interrupted run
therefore leaves only complete files, and ``resume=True`` runs only the chunks that are missing.
The number of draws and the chunk size are not part of the spec (the draws do not depend on them),
so a resumed study may also ask for more draws.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import io as pio
from .._validation import integer, real
from ..controllers.base import KernelController
from ..errors import ConfigError, ParameterError
from ..models._kernels import pack_plant
from ..models.params import StageParams
from ..models.twin import AXES, Realism, Stage, digital_twin
from ..simulation.engine import _sample, _timing, check_rate
from ._work import METRICS, PARAM_ORDER, Chunk
from .backends import run_chunks
from .uncertainty import Uncertainty

__all__ = ["Settings", "settings", "run_study", "controller_record", "study_lock", "FORMAT"]

FORMAT = "piezostage-scale-study"
FORMAT_VERSION = 1
#: spec keys that may change between a run and its resume (the draws do not depend on them)
_FREE_KEYS = ("draws", "chunk_draws", "piezostage_version")
_CHUNK_KEYS = ("draw", "status", "fail_step", "trip_step", "params") + METRICS


@dataclass(frozen=True)
class Settings:
    """validated settings common to every study (SI units)"""

    nominal: StageParams
    realism: Realism
    uncertainty: Uncertainty
    R: np.ndarray
    """reference samples (n_steps, 3) [m, m/s, m/s^2]"""
    duration: float
    fs: float
    substeps: int
    draws: int
    seed: int
    w0: int
    span: float
    window: float
    chunk_draws: int
    threads: int | None

    def spec(self) -> dict:
        return {"nominal": self.nominal.to_dict(), "realism": self.realism.to_dict(),
                "uncertainty": self.uncertainty.to_dict(), "seed": self.seed, "duration_s": self.duration,
                "fs_Hz": self.fs, "substeps": self.substeps, "window_s": self.window,
                "reference_sha256": hashlib.sha256(np.ascontiguousarray(self.R).tobytes()).hexdigest(),
                "draws": self.draws, "chunk_draws": self.chunk_draws}


def settings(*, plant, axis, uncertainty, realism, reference, duration, fs, substeps, draws, seed, window,
             chunk_draws, threads) -> Settings:
    """validate the arguments shared by monte_carlo and sweep"""
    if plant is None:
        plant = digital_twin()
    if isinstance(plant, Stage):
        if axis not in AXES:
            raise ParameterError(f"axis must be one of 'x', 'y', 'z', got {axis!r}")
        nominal = plant.nominal_params(axis)
        base_realism = plant.realism.replace(mismatch=None)  # the uncertainty replaces the fixed mismatch
    elif isinstance(plant, StageParams):
        nominal, base_realism = plant, Realism.ideal()
    else:
        raise ParameterError(f"plant must be a Stage (e.g. piezostage.digital_twin()) or the nominal StageParams, got "
                             f"{type(plant).__name__}")
    if realism is None:
        realism = base_realism
    elif not isinstance(realism, Realism):
        raise ParameterError(f"realism must be a Realism or None, got {type(realism).__name__}")
    if uncertainty is None:
        uncertainty = Uncertainty({})
    elif isinstance(uncertainty, dict):
        uncertainty = Uncertainty(uncertainty)
    elif isinstance(uncertainty, str):
        uncertainty = Uncertainty.parse(uncertainty)
    elif not isinstance(uncertainty, Uncertainty):
        raise ParameterError(f"uncertainty must be an Uncertainty, a dict of relative spreads or text like 'm=0.1', "
                             f"got {type(uncertainty).__name__}")
    uncertainty.check_nominal(nominal)
    fs, substeps, dt, n_steps = _timing(duration, fs, substeps)
    duration = real("duration", duration, positive=True)
    draws = integer("draws", draws, low=1, high=100_000_000)
    seed = integer("seed", seed, low=0)
    chunk_draws = integer("chunk_draws", chunk_draws, low=1, high=1_000_000)
    if threads is not None:
        threads = integer("threads", threads, low=1, high=4096)
    window = 0.5 * n_steps * dt if window is None else real("window", window, positive=True)
    n_win = int(round(window * fs))
    if not 2 <= n_win <= n_steps:
        raise ParameterError(f"window must span 2 to {n_steps} samples of the run ({2 * dt:g} to {n_steps * dt:g} s at "
                             f"fs={fs:g} Hz), got {window:g} s = {n_win} sample(s)")
    if reference is None:
        raise ParameterError("reference is required: a Signal in m, a number [m] or per-sample values")
    R = np.ascontiguousarray(_sample("reference", reference, n_steps, dt))
    rw = R[n_steps - n_win:, 0]
    span = float(rw.max() - rw.min())
    if not span > 0:  # constant reference: relative to the set-point, as `piezostage simulate`
        span = float(np.max(np.abs(rw)))
    if not span > 0:
        raise ParameterError("the reference is 0 over the evaluation window: per mille errors are undefined")
    check_rate(fs, substeps, [pack_plant(nominal, realism)])
    return Settings(nominal=nominal, realism=realism, uncertainty=uncertainty, R=R, duration=n_steps * dt, fs=fs,
                    substeps=substeps, draws=draws, seed=seed, w0=n_steps - n_win, span=span, window=n_win * dt,
                    chunk_draws=chunk_draws, threads=threads)


def check_controller(name: str, ctrl, fs: float) -> KernelController:
    if not isinstance(ctrl, KernelController):
        raise ParameterError(f"{name} must be a piezostage controller (e.g. AISMC(design_aismc(...))), got "
                             f"{type(ctrl).__name__}")
    if abs(1.0 / ctrl.dt - fs) > 1e-9 * fs:
        raise ParameterError(f"{name} runs at {1 / ctrl.dt:g} Hz but the study at fs={fs:g} Hz; design it for that rate")
    return ctrl


def controller_record(ctrl: KernelController) -> dict:
    """what identifies a controller in a spec: its kind, gains (if serialisable) and a digest of its kernel data"""
    from ..controllers.serialization import gains_to_dict

    b = ctrl.kernel
    digest = hashlib.sha256(b.params.tobytes() + b"|" + b.state0.tobytes()).hexdigest()
    rec = {"kind": getattr(ctrl, "kind", type(ctrl).__name__), "kernel_sha256": digest,
           "supervisor": ctrl.supervisor.to_dict()}
    rc = getattr(ctrl, "repetitive", None)
    if rc is not None:  # only when on: the records of studies without it stay as they were
        rec["repetitive"] = rc.to_dict()
    gains = getattr(ctrl, "gains", None)
    if gains is not None:
        try:
            rec["gains"] = json.loads(json.dumps(gains_to_dict(gains), default=_jsonable))
        except (TypeError, ValueError, AttributeError):
            pass
    return rec


def _jsonable(o):
    return o.to_dict() if isinstance(o, StageParams) else pio._json_default(o)


def _normalise(obj):
    """the JSON round trip of ``obj`` (tuples -> lists, numpy -> Python), for comparisons"""
    return json.loads(json.dumps(obj, default=_jsonable, allow_nan=True))


# ------------------------------------------------------------------------------------------------
# the study folder
# ------------------------------------------------------------------------------------------------
def study_lock(out):
    """hold the study folder ``out`` for this process while a study writes it (nothing if None): a
    second run on the same folder refuses at once (:class:`~piezostage.io.FolderBusyError`), so the
    folder never mixes two runs; nested calls in one process share the lock"""
    from contextlib import nullcontext

    return nullcontext() if out is None else pio.folder_lock(out, what="study folder", subfolders=("chunks",))


def _chunk_path(folder: Path, point: int, lo: int, hi: int) -> Path:
    return folder / "chunks" / f"p{point:04d}_d{lo:09d}-{hi:09d}.npz"


def _open_folder(out, spec: dict, *, resume: bool, overwrite: bool) -> Path:
    folder = pio.ensure_dir(out)
    pio.ensure_dir(folder / "chunks")
    spec_path = folder / "spec.json"
    if spec_path.exists():
        if resume:
            try:
                stored = json.loads(spec_path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise ConfigError(f"cannot resume: {str(spec_path)!r} is unreadable ({exc})") from exc
            _compare(stored, _normalise(spec), spec_path)
        elif overwrite:
            for f in (folder / "chunks").glob("p*_d*.npz"):
                f.unlink()
        else:
            raise ConfigError(f"{str(folder)!r} already holds a study (spec.json); pass resume=True (--resume) to "
                              f"continue it or overwrite=True (--overwrite) to start it again")
    pio.write_json(spec_path, spec)
    return folder


def _compare(stored: dict, current: dict, path: Path) -> None:
    if stored.get("format") != FORMAT:
        raise ConfigError(f"cannot resume: {str(path)!r} is not a piezostage study spec (format={stored.get('format')!r})")
    keys = sorted((set(stored) | set(current)) - set(_FREE_KEYS))
    diff = [k for k in keys if stored.get(k) != current.get(k)]
    if diff:
        k = diff[0]
        raise ConfigError(f"cannot resume the study in {str(path.parent)!r}: its spec differs in {', '.join(diff)} "
                          f"(stored {k}={_short(stored.get(k))}, now {_short(current.get(k))}); use the same settings, "
                          f"another folder, or overwrite=True (--overwrite)")


def _short(v) -> str:
    s = json.dumps(v)
    return s if len(s) <= 120 else s[:117] + "..."


def _load_chunk(path: Path, lo: int, hi: int):
    """the stored result of a chunk, or None if it is absent or not the expected one"""
    if not path.exists():
        return None
    try:
        with np.load(path) as z:
            res = {k: z[k] for k in _CHUNK_KEYS}
    except (OSError, ValueError, KeyError):
        return None
    if res["draw"].shape != (hi - lo,) or int(res["draw"][0]) != lo:
        return None
    return res


# ------------------------------------------------------------------------------------------------
# the run
# ------------------------------------------------------------------------------------------------
def run_study(kind: str, s: Settings, controllers: list, extra_spec: dict, *, out, resume: bool, overwrite: bool,
              backend, workers, progress) -> list[dict]:
    """run every (point, chunk) of the study; returns per point the per-draw arrays in draw order.

    ``controllers[p]`` is the controller of grid point p, or None (a point whose design failed: no
    draws run). ``progress(done, total)`` is called with draw counts as chunks complete.
    """
    if not isinstance(resume, bool) or not isinstance(overwrite, bool):
        raise ParameterError(f"resume and overwrite must be True or False, got resume={resume!r}, overwrite={overwrite!r}")
    if resume and overwrite:
        raise ParameterError("give resume=True or overwrite=True, not both")
    if resume and out is None:
        raise ParameterError("resume=True needs out= (the folder of the study to continue)")
    if progress is not None and not callable(progress):
        raise ParameterError(f"progress must be callable as progress(done_draws, total_draws), got {type(progress).__name__}")
    spec = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, **s.spec(), **extra_spec,
            "controllers": [None if c is None else controller_record(c) for c in controllers]}
    from .. import __version__

    spec["piezostage_version"] = __version__
    folder = None if out is None else _open_folder(out, _normalise(spec), resume=resume, overwrite=overwrite)
    bounds = list(range(0, s.draws, s.chunk_draws)) + [s.draws]
    results: dict[tuple[int, int], dict] = {}
    todo = []
    for p, ctrl in enumerate(controllers):
        if ctrl is None:
            continue
        for lo, hi in zip(bounds[:-1], bounds[1:]):
            stored = _load_chunk(_chunk_path(folder, p, lo, hi), lo, hi) if (folder is not None and resume) else None
            if stored is not None:
                results[(p, lo)] = stored
            else:
                todo.append(Chunk(point=p, lo=lo, hi=hi, controller=ctrl, nominal=s.nominal, uncertainty=s.uncertainty,
                                  realism=s.realism, seed=s.seed, duration=s.duration, fs=s.fs, substeps=s.substeps,
                                  w0=s.w0, span=s.span, threads=s.threads))
    total = s.draws * sum(c is not None for c in controllers)
    done = total - sum(c.hi - c.lo for c in todo)
    if progress is not None:
        progress(done, total)
    for c, res in run_chunks(todo, s.R, backend=backend, workers=workers):
        if folder is not None:
            pio.write_npz(_chunk_path(folder, c.point, c.lo, c.hi), res)
        results[(c.point, c.lo)] = res
        done += c.hi - c.lo
        if progress is not None:
            progress(done, total)
    out_points = []
    for p, ctrl in enumerate(controllers):
        if ctrl is None:
            out_points.append(None)
            continue
        parts = [results[(p, lo)] for lo in bounds[:-1]]
        out_points.append({k: np.concatenate([r[k] for r in parts]) for k in _CHUNK_KEYS})
    return out_points


def clopper_pearson(k: int, n: int, level: float = 0.95) -> list[float]:
    """the exact (Clopper-Pearson) two-sided ``level`` interval of a probability seen ``k`` times in ``n`` trials"""
    from scipy.stats import beta

    a = 0.5 * (1.0 - level)
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a, k + 1, n - k))
    return [lo, hi]


#: the metric a tolerance applies to: the largest tracking error over the evaluation window
TOLERANCE_METRIC = "e_max_permille"


def summarise(metrics: dict, status: np.ndarray, draws: np.ndarray, quantiles=(0.05, 0.5, 0.95, 0.99),
              trip_step: np.ndarray | None = None, *, tolerance: float | None = None) -> dict:
    """summary statistics over the draws with ``status == "ok"``, the failed draws by status (first 50
    of each) with a 95 % Clopper-Pearson interval of the failure probability (a run that did not end),
    the worst draw of each metric, and the draws whose controller supervisor tripped (``n_tripped``,
    first 50). With ``tolerance`` [per mille]: the probability that a plant
    misses it (its ``e_max_permille`` above it, or its run failed), with its 95 % interval: success
    told from accuracy."""
    ok = status == "ok"
    n, n_ok = int(status.size), int(ok.sum())
    n_fail = n - n_ok
    out = {"n_draws": n, "n_ok": n_ok, "n_failed": n_fail,
           "failure_probability": {"estimate": n_fail / n, "ci95": clopper_pearson(n_fail, n)},
           "failed_draws": {str(c): [int(d) for d in draws[status == c][:50]] for c in np.unique(status[~ok])},
           "metrics": {}}
    if trip_step is not None:
        tripped = trip_step >= 0
        out["n_tripped"] = int(tripped.sum())
        out["tripped_draws"] = [int(d) for d in draws[tripped][:50]]
    if tolerance is not None:
        tol = real("tolerance", tolerance, positive=True)
        over = ok & (np.nan_to_num(metrics[TOLERANCE_METRIC], nan=np.inf) > tol)
        k = int(over.sum()) + n_fail
        out["tolerance"] = {"metric": TOLERANCE_METRIC, "permille": tol, "n_exceeding": k,
                            "n_exceeding_ok": int(over.sum()),
                            "exceedance_probability": {"estimate": k / n, "ci95": clopper_pearson(k, n)},
                            "exceeding_draws": [int(d) for d in draws[over | ~ok][:50]]}
    for name in METRICS:
        v = metrics[name][ok]
        if v.size == 0:
            out["metrics"][name] = None
            continue
        iw = int(np.argmax(v))
        out["metrics"][name] = {
            "mean": float(np.mean(v)),
            "sem": float(np.std(v, ddof=1) / math.sqrt(v.size)) if v.size > 1 else None,
            "std": float(np.std(v, ddof=1)) if v.size > 1 else None,
            "min": float(np.min(v)),
            **{f"q{round(q * 100):02d}": float(np.quantile(v, q)) for q in quantiles},
            "max": float(v[iw]),
            "worst_draw": int(draws[ok][iw]),
        }
    return out


def param_columns(params: np.ndarray, fields) -> dict[str, np.ndarray]:
    from .uncertainty import column_name

    return {column_name(f): params[:, PARAM_ORDER.index(f)] for f in fields}


def table_text(columns: dict) -> str:
    """CSV text: header of column names, one row per entry; floats with 10 significant digits, a
    non-finite value (a failed draw's metric) as ``nan``, text and integers as they are"""
    names = list(columns)
    cols = [np.asarray(columns[k]) for k in names]
    n = cols[0].shape[0] if cols else 0
    if any(c.shape != (n,) for c in cols):
        raise ParameterError(f"table columns must all have {n} entries")

    def fmt(v):
        if isinstance(v, (float, np.floating)):
            return f"{float(v):.10g}" if math.isfinite(v) else "nan"
        return str(v)

    lines = [",".join(names)] + [",".join(fmt(c[i]) for c in cols) for i in range(n)]
    return "\n".join(lines) + "\n"
