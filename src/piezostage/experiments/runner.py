"""The paper's study, end to end (METHOD §6): identify, design, track, measure, report.

:func:`run_study` runs a validated :class:`~piezostage.experiments.config.SuiteConfig`:

1. **identification** on the plant (the full-realism digital twin by default): the seed's two
   open-loop excitations on axis x, one ``hfm`` model fitted to both records (Figs. 2-3 of the
   paper: measured vs model hysteresis loops);
2. **design** of the AISMC (per nominal mode) and of the three baselines (PID+FF, SMC, SMC+PI) from
   the *identified* model, not from the true parameters;
3. **tracking experiments** on the plant, every controller on the same noise draw;
4. **metrics** per experiment, controller and axis (:mod:`~piezostage.experiments.metrics`);
5. the **report** (``report.html``, ``report.md``) over the results (``metrics.json``,
   ``designs.json``, SVG figures); the run's provenance (dates, wall times, machine) goes to
   ``run.json`` and the report's last section only (:mod:`piezostage.reports.provenance`).

Design and experiment tasks are pure functions of the config (and the identified model), so
``jobs > 1`` (a process pool) gives the same numbers as a serial run. Every file is written
atomically; ``metrics.json`` is rewritten after each finished experiment (``"status": "partial"``)
so an interrupted run leaves complete, valid files.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import io as pio
from ..reports.experiment_figures import LABELS
from ..errors import ConfigError, DataError, PiezostageError, SimulationError
from .config import ExperimentConfig, SuiteConfig, check_reachable, controller_kinds, derived_seed, reference_bounds
from .metrics import tracking_metrics, transient_metrics

__all__ = ["run_study", "preflight", "StudyResult", "CONTROLLER_LABELS", "comparison_rows"]

#: display names of the controllers (report, tables, legends)
CONTROLLER_LABELS = LABELS

#: the main figures of metrics.json records, in this order
RECORD_KEYS = ("experiment", "axis", "controller", "status", "e_rms_permille", "e_max_permille", "e_rms_nm",
               "e_max_nm")


# ------------------------------------------------------------------------------------------------
# progress reporting (the CLI plugs a rich display in here)
# ------------------------------------------------------------------------------------------------
class NullProgress:
    """progress sink: ``start(total)``, then ``advance(description)`` after every unit of work"""

    def start(self, total: int) -> None:
        pass

    def advance(self, description: str) -> None:
        pass

    def note(self, description: str) -> None:
        pass


# ------------------------------------------------------------------------------------------------
# preflight: every check that can fail on the user's input, before any long work
# ------------------------------------------------------------------------------------------------
def preflight(config: SuiteConfig, out) -> Path:
    """check the config against the plant (reachable band), the controller modules and the output
    folder; return the output folder. Raises ConfigError / DataError."""
    if not isinstance(config, SuiteConfig):
        raise ConfigError(f"config must be a SuiteConfig (see load_config), got {type(config).__name__}")
    check_reachable(config)
    config.stage()  # realism overrides valid
    for e in config.experiments:
        if e.realism:
            config.stage(e.realism)
    for name in config.all_controllers:
        _controller_api(name)
    if config.design_model == "identified":
        _identifier_api(config.identification.family)
    folder = pio.ensure_dir(out)
    try:  # a real write probe: os.access() says yes to root on read-only mounts
        fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise DataError(f"output folder {str(folder)!r} is not writable: {exc.strerror or exc}") from None
    return folder


def _controller_api(name: str):
    """(design function, controller class) of a registered controller family"""
    from ..controllers import registry

    try:
        fam = registry.family(name)
        return fam.design_function(), fam.controller
    except (ImportError, AttributeError, PiezostageError) as exc:
        raise ConfigError(f"controller {name!r} is not available in this installation ({exc}); "
                          f"remove it from the config's controllers") from None


def _identifier_api(family: str):
    """the estimator class of an identification family"""
    try:
        from ..identification import ESTIMATORS
    except ImportError as exc:
        raise ConfigError(f"identification is not available in this installation ({exc}); set "
                          "study.design_model = \"nominal\" to design from the nominal model") from None
    if family not in ESTIMATORS:
        raise ConfigError(f"identification.family {family!r} is not available; known: {', '.join(ESTIMATORS)}")
    return ESTIMATORS[family]


# ------------------------------------------------------------------------------------------------
# 1. identification
# ------------------------------------------------------------------------------------------------
@dataclass
class Identification:
    model: object
    """the design model: an IdentifiedModel, or the plant's Stage for design_model = 'nominal'"""
    records: dict = field(default_factory=dict)
    """excitation -> dict(t, u, y, x, y_model)"""
    summary: dict = field(default_factory=dict)
    """what metrics.json reports (no timings: reruns give identical files)"""
    fit_s: float = 0.0


def _record(stage, name: str, duration: float, fs: float, substeps: int, seed: int):
    from ..signals import EXCITATIONS
    from ..simulation import simulate

    res = simulate(stage, excitation=EXCITATIONS[name](), axis="x", duration=duration, fs=fs, substeps=substeps,
                   seed=seed)
    return res.t, res.u[:, 0].copy(), res.y[:, 0].copy(), res.x[:, 0].copy()


def identify(config: SuiteConfig, progress=None) -> Identification:
    """record the seed's excitations on the plant, fit one model to ``identification.design_record``
    (the controllers' design model) and validate it on every record (the paper's Figs. 2-3)"""
    progress = progress or NullProgress()
    stage = config.stage()
    ic = config.identification
    if config.design_model == "nominal":
        progress.advance("identification skipped (design from the nominal model)")
        return Identification(model=stage, summary={"design_model": "nominal"})
    Estimator = _identifier_api(ic.family)
    dt = 1.0 / config.fs
    recs = {}
    for i, name in enumerate(ic.excitations):
        t, u, y, x = _record(stage, name, ic.duration, config.fs, config.substeps, (ic.seed + i) % 2**31)
        recs[name] = {"t": t, "u": u, "y": y, "x": x}
    r = recs[ic.design_record]
    t0 = time.perf_counter()
    try:
        est = Estimator(dynamics=ic.dynamics, seed=ic.seed).fit(r["u"], r["y"], dt=dt)
    except PiezostageError as exc:
        raise type(exc)(f"identification on the plant's {ic.design_record} record failed: {exc}") from exc
    fit_s = time.perf_counter() - t0
    summary = {"design_model": "identified", "family": ic.family, "dynamics": est.model_.dynamics,
               "excitations": list(ic.excitations), "design_record": ic.design_record, "duration_s": ic.duration,
               "records": {}}
    for name, r in recs.items():
        r["y_model"] = np.asarray(est.predict(r["u"]), dtype=float).reshape(-1)
        err = r["y_model"] - r["y"]
        span = float(np.ptp(r["y"]))
        rms = float(np.sqrt(np.mean(err**2)))
        summary["records"][name] = {
            "role": "fit" if name == ic.design_record else "validation",
            "u_range_V": [float(r["u"].min()), float(r["u"].max())],
            "y_range_um": [float(r["y"].min()) * 1e6, float(r["y"].max()) * 1e6],
            "model_rms_nm": rms * 1e9, "model_rms_permille": rms / span * 1e3 if span > 0 else None,
            "model_max_nm": float(np.max(np.abs(err))) * 1e9}
    summary["model"] = _model_summary(est.model_, stage)
    progress.advance(f"identified {ic.family} ({est.model_.dynamics}) on {ic.design_record} in {fit_s:.1f} s")
    return Identification(model=est.model_, records=recs, summary=summary, fit_s=fit_s)


def _model_summary(model, stage) -> dict:
    params = getattr(model, "params", model)
    true = stage.true_params("x")
    out = {"identified": {}, "true": {}}
    for k, v in params.invariants().items():
        out["identified"][k] = float(v)
    out["params"] = params.to_dict()
    for k, v in true.invariants().items():
        out["true"][k] = float(v)
    for attr in ("dead_time", "noise_rms", "offset", "dynamics", "family"):
        if hasattr(model, attr):
            v = getattr(model, attr)
            out[attr] = float(v) if isinstance(v, (int, float, np.floating)) else str(v)
    return out


# ------------------------------------------------------------------------------------------------
# 2. design
# ------------------------------------------------------------------------------------------------
#: suite config keys of the AISMC design options -> design_aismc keywords
_AISMC_OPTIONS = (("bandwidth_hz", "bandwidth"), ("T_f_s", "T_f"), ("tau_min_s", "tau_min"),
                  ("fixed_time_bandwidth_hz", "fixed_time_bandwidth"))


def _config_options(name: str, exp: ExperimentConfig) -> tuple:
    """the design options the suite config sets for family ``name`` (only the AISMC has a config table)"""
    return tuple(sorted(exp.aismc.to_dict().items())) if name == "aismc" else ()


def _design_key(name: str, exp: ExperimentConfig, axis: str) -> tuple:
    """(family, operating span [m] or None, config options): one design per distinct key. The span of the
    reference is a design input of every family whose design function takes ``span`` (B3)."""
    from ..controllers import registry

    span = None
    if registry.family(name).accepts("span"):
        lo, hi = reference_bounds(exp)[axis]
        span = (round(lo, 12), round(hi, 12))
    return (name, span, _config_options(name, exp))


def _design_label(key: tuple) -> str:
    name, span, options = key
    parts = [name]
    if span is not None:
        parts.append(f"[{span[0] * 1e6:.2f}, {span[1] * 1e6:.2f}] um")
    if options:
        parts.append(", ".join(f"{k}={v}" for k, v in options))
    return " ".join(parts)


def _design_task(key: tuple, model, fs: float, plant=None, seed: int = 0):
    """design one controller; returns (key, gains, seconds, error message or None).

    ``model`` is the design model (identified); ``plant`` the Stage on which open-loop design
    experiments are recorded (the family's ``plant_inputs``, e.g. the 1 Hz record of the SMC +
    inverse-PI design, METHOD §5 B3)."""
    from ..controllers import registry

    t0 = time.perf_counter()
    name, span, options = key
    _controller_api(name)  # a ConfigError for a family that is not available
    fam = registry.family(name)
    try:
        opts = dict(options)
        kw = {arg: opts[k] for k, arg in _AISMC_OPTIONS if k in opts}
        if "mode" in opts:
            kw["mode"] = opts["mode"]
        if span is not None:
            kw["span"] = span
        if fam.accepts("seed"):
            kw["seed"] = seed
        if plant is not None and fam.plant_inputs is not None:
            kw.update(fam.plant_inputs(plant, fs=fs, span=span, seed=seed))
        gains = fam.design_gains(model, fs=fs, **kw)
    except PiezostageError as exc:
        return key, None, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"
    return key, gains, time.perf_counter() - t0, None


def _gains_summary(gains) -> dict:
    if gains is None:
        return {}
    d = gains.to_dict() if hasattr(gains, "to_dict") else {}
    return _jsonable(d)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    if hasattr(obj, "to_dict"):
        return _jsonable(obj.to_dict())
    return str(obj)


# ------------------------------------------------------------------------------------------------
# 3.-4. one experiment: every controller on the same plant and noise draw, metrics, figures
# ------------------------------------------------------------------------------------------------
@dataclass
class ExperimentOutcome:
    name: str
    records: list
    figures: list
    seconds: float
    trace: dict = field(default_factory=dict)
    """small arrays for the cross-experiment figures (transient test)"""


def run_experiment(config: SuiteConfig, exp: ExperimentConfig, gains: dict, out: Path | None,
                   figures: bool = True) -> ExperimentOutcome:
    """simulate ``exp`` with every controller; ``gains`` maps design keys to gain sets"""
    from ..simulation import simulate

    t0 = time.perf_counter()
    stage = config.stage(exp.realism)
    sigs = exp.signals()
    runs = {}
    records = []
    for name in exp.controllers:
        _, cls = _controller_api(name)
        ctrl, failed = {}, None
        for a in exp.axes:
            g = gains.get(_design_key(name, exp, a))
            if g is None:
                failed = "design failed"
                break
            ctrl[a] = cls(g)
        res = None
        if failed is None:
            try:
                res = simulate(stage, controller=ctrl, reference=sigs, axis=exp.axes, duration=exp.duration,
                               fs=config.fs, substeps=config.substeps, seed=exp.seed)
            except SimulationError as exc:
                failed = f"simulation failed: {exc}"
        for a in exp.axes:
            rec = {"experiment": exp.name, "axis": a, "controller": name, "status": "ok" if failed is None else "failed"}
            if failed is not None:
                rec.update({k: None for k in RECORD_KEYS[4:]})
                rec["error"] = failed
                records.append(rec)
                continue
            j = res.axis_index(a)
            p = stage.true_params(a)
            k_hat = res.monitors["K_hat"][:, j] if "K_hat" in res.monitors else None
            m = tracking_metrics(res.t, res.r[:, j], res.x[:, j], res.y[:, j], res.u[:, j], t_start=exp.t_window,
                                 k_hat=k_hat, u_min=p.u_min, u_max=p.u_max,
                                 t_control=stage.realism.delay_samples / config.fs)
            if not all(math.isfinite(v) for v in m.values() if isinstance(v, float)):
                rec["status"] = "failed"
                rec["error"] = "non-finite metrics"
            rec.update(m)
            if exp.reference.kind == "transient":
                rec.update(transient_metrics(res.t, res.r[:, j], res.x[:, j], res.u[:, j]))
            rec["duration_s"] = exp.duration
            rec["seed"] = exp.seed
            # the controller's supervisor (controllers.supervisor): a trip means the run ended in its safe action
            rec["tripped"] = bool(res.tripped[j])
            rec["trip_time_s"] = float(res.trip_time[j]) if res.tripped[j] else None
            if res.tripped[j]:
                rec["trip_cause"] = res.trip_causes[j]
            records.append(rec)
        if res is not None:
            runs[name] = res
    files = []
    if figures and out is not None and runs:
        from ..reports import experiment_figures as ef

        files = ef.experiment_figures(exp, runs, Path(out))
    trace = {}
    if exp.reference.kind == "transient":
        n = min(int(round(0.02 * config.fs)), runs[next(iter(runs))].n_steps) if runs else 0
        for name, res in runs.items():
            trace[name] = {"t": res.t[:n].copy(), "e": (res.x[:n, 0] - res.r[:n, 0]).copy()}
    return ExperimentOutcome(exp.name, records, files, time.perf_counter() - t0, trace)


# ------------------------------------------------------------------------------------------------
# the study
# ------------------------------------------------------------------------------------------------
@dataclass
class StudyResult:
    records: list
    identification: dict
    designs: dict
    timings: dict
    figures: list
    out: Path
    metrics_path: Path
    report_path: Path


def comparison_rows(records: list, metric: str = "e_rms_permille") -> list:
    """[(experiment, axis, {controller: value})] in record order"""
    rows, index = [], {}
    for r in records:
        key = (r["experiment"], r["axis"])
        if key not in index:
            index[key] = len(rows)
            rows.append((r["experiment"], r["axis"], {}))
        rows[index[key]][2][r["controller"]] = r.get(metric)
    return rows


def _metrics_doc(config, records, ident, status, loops=None, **phases) -> dict:
    """metrics.json: the records, the identification, and each study phase's document (``loops``,
    and the phases given by keyword, e.g. ``learning``) when it ran"""
    from .. import __version__

    doc = {"version": __version__, "suite": config.name, "quick": config.quick, "status": status,
           "units": {"e_rms_permille": "per mille of the reference range over the window", "e_rms_nm": "nm",
                     "du_std_mV": "mV", "u_tv_V": "V", "k_hat_mean": "m/s^2", "saturation_s": "s"},
           "identification": _jsonable(ident), "experiments": _jsonable(records)}
    if loops is not None:
        doc["loops"] = _jsonable(loops)
    doc.update({k: _jsonable(v) for k, v in phases.items() if v is not None})
    return doc


def _sorted_records(config, outcomes) -> list:
    out = []
    for e in config.experiments:
        if e.name in outcomes:
            recs = outcomes[e.name].records
            for a in e.axes:
                for c in controller_kinds():
                    out.extend(r for r in recs if r["axis"] == a and r["controller"] == c)
    return out


def run_study(config: SuiteConfig, out, *, jobs: int = 1, progress=None, figures: bool = True) -> StudyResult:
    """run the whole study of ``config`` and write its outputs to the folder ``out``

    ``jobs``: worker processes; ``progress``: a progress callback; ``figures``: write the figures.
    The folder is held for the run (:func:`piezostage.io.folder_lock`): a second run on it refuses
    at once. Every file is replaced atomically, so an interrupted run leaves complete files only,
    and a rerun writes the same study, byte for byte (outside the provenance).
    """
    progress = progress or NullProgress()
    jobs = int(jobs)
    if jobs < 1:
        raise ConfigError(f"jobs must be >= 1, got {jobs}")
    with pio.folder_lock(out, what="output folder"):
        return _run_study(config, out, jobs=jobs, progress=progress, figures=figures)


def _run_study(config: SuiteConfig, out, *, jobs: int, progress, figures: bool) -> StudyResult:
    t_all = time.perf_counter()
    folder = preflight(config, out)
    timings = {}
    n_ident = 1
    keys = []
    for e in config.experiments:
        for name in e.controllers:
            for a in e.axes:
                k = _design_key(name, e, a)
                if k not in keys:
                    keys.append(k)
    progress.start(n_ident + len(keys) + len(config.experiments) + 1)

    # 1. identification (serial: everything else depends on it)
    t0 = time.perf_counter()
    ident = identify(config, progress)
    fig_files = []
    if figures and ident.records:
        from ..reports import experiment_figures as ef

        ic = config.identification
        for name, r in ident.records.items():
            role = "fitted" if name == ic.design_record else f"validation; model fitted to {ic.design_record}"
            fig_files.append(ef.identification_figure(
                r["t"], r["u"], r["y"], r["y_model"], ef.figure_path(folder, f"identification-{name}"),
                title=f"{name} on the plant: measured vs identified {ic.family} model ({role})"))
    timings["identification_s"] = time.perf_counter() - t0
    timings["identification_fit_s"] = ident.fit_s

    pool = _pool(jobs) if jobs > 1 else None
    try:
        # 2. designs
        t0 = time.perf_counter()
        gains, done = {}, {}
        plant = config.stage()
        dseed = derived_seed(config.seed, "design")
        for key, g, secs, err in _map(pool, _design_task, [(k, ident.model, config.fs, plant, dseed) for k in keys]):
            gains[key] = g
            done[key] = (secs, err)
            progress.advance(f"designed {key[0]}" + (f" (failed: {err})" if err else ""))
        designs, design_results = {}, {}
        for key in keys:
            secs, err = done[key]
            designs[_design_label(key)] = {"controller": key[0], "seconds": secs, "error": err}
            design_results[_design_label(key)] = {"controller": key[0], "error": err,
                                                  "gains": _gains_summary(gains[key])}
        pio.write_json(folder / "designs.json", _jsonable(design_results))
        timings["design_s"] = time.perf_counter() - t0

        # 2b. each design's loop on the plant, linearised (and measured, unless quick)
        t0 = time.perf_counter()
        from .loops import loop_phase

        loops, loop_figs = loop_phase({_design_label(k): (k[0], gains[k]) for k in keys}, plant, folder,
                                      measure=not config.quick, figures=figures,
                                      seed=derived_seed(config.seed, "loops"), progress=progress)
        fig_files.extend(loop_figs)
        timings["loops_s"] = time.perf_counter() - t0

        # 2c. a learned feedforward on top of each controller kind (issue 12)
        t0 = time.perf_counter()
        from .learning_phase import learning_phase

        multi_exp = _reference_experiment(config)
        learning, learning_figs = learning_phase(
            _phase_designs(config, keys, gains, multi_exp), ident.model, plant, folder,
            multi=multi_exp.signals()["x"] if multi_exp is not None else None, fs=config.fs, quick=config.quick,
            figures=figures, seed=derived_seed(config.seed, "learning"), substeps=config.substeps, progress=progress)
        fig_files.extend(learning_figs)
        timings["learning_s"] = time.perf_counter() - t0

        # 3.-4. experiments
        t0 = time.perf_counter()
        if pool is not None:
            # load (or compile) every closed loop here, then fork the workers: they inherit it
            pool.shutdown(wait=True)
            _warm_up(config, gains)
            timings["warm_up_s"] = time.perf_counter() - t0
            pool = _pool(jobs)
        outcomes = {}
        exp_times = {}
        args = [(config, e, {k: gains[k] for k in keys}, folder, figures) for e in config.experiments]
        for oc in _map(pool, run_experiment, args):
            outcomes[oc.name] = oc
            exp_times[oc.name] = oc.seconds
            fig_files.extend(oc.figures)
            pio.write_json(folder / "metrics.json", _metrics_doc(config, _sorted_records(config, outcomes),
                                                                 ident.summary, "partial", loops, learning=learning))
            best = [r for r in oc.records if r.get("e_rms_permille") is not None and r["controller"] == "aismc"]
            note = f" (AISMC {best[0]['e_rms_permille']:.2f} per mille)" if best else ""
            progress.advance(f"{oc.name}{note}")
        timings["experiments_s"] = time.perf_counter() - t0
        timings["experiment_s"] = exp_times
    except BaseException:  # Ctrl-C or an error: the workers stop now (their files are complete or absent)
        if pool is not None:
            _stop_workers(pool)
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    # 5. report
    t0 = time.perf_counter()
    records = _sorted_records(config, outcomes)
    metrics_path = pio.write_json(folder / "metrics.json",
                                  _metrics_doc(config, records, ident.summary, "complete", loops, learning=learning))
    traces = {name: oc.trace for name, oc in outcomes.items() if oc.trace}
    if figures:
        from ..reports import experiment_figures as ef

        fig_files.append(ef.comparison_figure(records, ef.figure_path(folder, "comparison")))
        if traces:
            fig_files.append(ef.transient_figure(traces, ef.figure_path(folder, "transient")))
    timings["figures_report_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_all
    from ..reports.provenance import run_environment

    run_info = {
        **run_environment(), "command": "reproduce", "quick": config.quick, "jobs": jobs,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(time.time() - timings["total_s"])),
        "config": config.to_dict(),
        "seeds": {"study": config.seed, "identification": config.identification.seed,
                  "experiments": {e.name: e.seed for e in config.experiments}},
        "timings": timings, "designs": designs,
    }
    pio.write_json(folder / "run.json", _jsonable(run_info))
    from ..reports.report import write_report

    report_path = write_report(folder,
                               metrics=_metrics_doc(config, records, ident.summary, "complete", loops, learning=learning),
                               run=_jsonable(run_info), figures=[Path(f).name for f in fig_files])
    timings["total_s"] = time.perf_counter() - t_all
    progress.advance("report written")
    return StudyResult(records=records, identification=ident.summary, designs=designs, timings=timings,
                       figures=fig_files, out=folder, metrics_path=metrics_path, report_path=report_path)


def _reference_experiment(config: SuiteConfig):
    """the suite's multi-frequency experiment on axis x (the paper's headline), or None"""
    return next((e for e in config.experiments if e.reference.kind == "multi" and "x" in e.axes), None)


def _phase_designs(config: SuiteConfig, keys: list, gains: dict, exp=None) -> dict:
    """controller kind -> (design label, gains or None) of its design for ``exp`` on axis x (a study
    phase that runs each kind once), else its first design"""
    out = {}
    for key in keys:
        kind = key[0]
        if kind in out:
            continue
        if exp is not None and kind in exp.controllers:
            k = _design_key(kind, exp, "x")
            out[kind] = (_design_label(k), gains.get(k))
        else:
            out[kind] = (_design_label(key), gains[key])
    return out


def _pool(jobs: int) -> ProcessPoolExecutor:
    import multiprocessing as mp

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    return ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),))


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.terminate()
        except (OSError, ValueError, AttributeError):
            pass


def _worker_init(parent: int) -> None:
    """a pool worker ends with the run: killed with its parent (Linux: the parent-death signal), so a
    killed run leaves no orphan writing figures into the folder after it. Ctrl-C is the parent's to
    handle: it stops the workers (a worker interrupted on its own would print a traceback)."""
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)


def _warm_up(config: SuiteConfig, gains: dict) -> None:
    """run every controller type for a few samples so its compiled loop exists before forking"""
    from ..simulation import simulate

    stage = config.stage()
    seen = set()
    for key, g in gains.items():
        if g is None or key[0] in seen:
            continue
        seen.add(key[0])
        _, cls = _controller_api(key[0])
        try:
            simulate(stage, controller=cls(g), reference=config.experiments[0].reference.signal(), axis="x",
                     duration=3.0 / config.fs, fs=config.fs, substeps=config.substeps, seed=0)
        except SimulationError:
            pass


def _map(pool, fn, arglist):
    """yield fn(*args) for each args, in completion order (serial when pool is None)"""
    if pool is None:
        for args in arglist:
            yield fn(*args)
        return
    pending = {pool.submit(fn, *args) for args in arglist}
    try:
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
    finally:
        for f in pending:
            f.cancel()
