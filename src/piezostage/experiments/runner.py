"""The paper's study, end to end (METHOD §6): identify, design, track, measure, report.

:func:`run_study` runs a validated :class:`~piezostage.experiments.config.SuiteConfig`:

1. **identification** on the plant (the full-realism digital twin by default): the seed's two
   open-loop excitations on axis x, one ``hfm`` model fitted to both records (Figs. 2-3 of the
   paper: measured vs model hysteresis loops);
2. **design** of the AISMC (per nominal mode) and of the three baselines (PID+FF, SMC, SMC+PI) from
   the *identified* model, not from the true parameters;
3. **tracking experiments** on the plant, every controller on the same noise draw;
4. **metrics** per experiment, controller and axis (:mod:`~piezostage.simulation.metrics`);
5. the **report** (``report.html``, ``report.md``) over the results (``metrics.json``,
   ``designs.json``, SVG figures); the run's provenance (dates, wall times, machine) goes to
   ``run.json`` and the report's last section only (:mod:`piezostage.reports.provenance`).

Design and experiment tasks are pure functions of the config (and the identified model), so
``jobs > 1`` (a process pool) gives the same numbers as a serial run. Every file is written
atomically; ``metrics.json`` is rewritten after each finished experiment (``"status": "partial"``)
so an interrupted run leaves complete, valid files.
"""

from __future__ import annotations

import heapq
import itertools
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
from ..simulation.metrics import contact_metrics, tracking_metrics, transient_metrics

__all__ = ["run_study", "preflight", "StudyResult", "CONTROLLER_LABELS", "comparison_rows", "compare_phase",
           "VARIANT_COLUMNS"]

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
        try:
            os.unlink(probe)
        except FileNotFoundError:  # a folder_lock's clean-up of leftovers took it: it was written all the same
            pass
    except OSError as exc:
        raise DataError(f"output folder {str(folder)!r} is not writable: {exc.strerror or exc}") from None
    return folder


def _controller_api(name: str):
    """(design function, controller class) of a registered controller family (its design: ``tuning.family``)"""
    from .. import tuning

    try:
        fam = tuning.family(name)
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
                  ("fixed_time_bandwidth_hz", "fixed_time_bandwidth"), ("variant", "variant"))


def _config_options(name: str, exp: ExperimentConfig) -> tuple:
    """the design options the suite config sets for family ``name`` (only the AISMC has a config table)"""
    return tuple(sorted(exp.aismc.to_dict().items())) if name == "aismc" else ()


def _design_key(name: str, exp: ExperimentConfig, axis: str) -> tuple:
    """(family, operating span [m] or None, config options): one design per distinct key. The span of the
    reference is a design input of every family whose design function takes ``span`` (B3)."""
    from .. import tuning

    span = None
    if tuning.family(name).accepts("span"):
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


def _plant_inputs_task(key: tuple, fs: float, plant, seed: int = 0):
    """(key, the design keywords that family ``key[0]`` records on the plant, seconds): the open-loop
    design experiments (``ControllerFamily.plant_inputs``) need no identified model, so a parallel
    study runs them beside the fit; ``{}`` for a family without them. A failure is the design's
    (re-run inside it, where it is reported as a failed design)."""
    from .. import tuning

    t0 = time.perf_counter()
    name, span, _ = key
    fam = tuning.family(name)
    try:
        kw = {} if fam.plant_inputs is None else fam.plant_inputs(plant, fs=fs, span=span, seed=seed)
    except PiezostageError:
        kw = None
    return key, kw, time.perf_counter() - t0


def _design_task(key: tuple, model, fs: float, plant=None, seed: int = 0, plant_inputs: dict | None = None):
    """design one controller; returns (key, gains, seconds, error message or None).

    ``model`` is the design model (identified); ``plant`` the Stage on which open-loop design
    experiments are recorded (the family's ``plant_inputs``, e.g. the 1 Hz record of the SMC +
    inverse-PI design, METHOD §5 B3), unless ``plant_inputs`` holds them already (recorded by
    :func:`_plant_inputs_task`)."""
    from .. import tuning

    t0 = time.perf_counter()
    name, span, options = key
    _controller_api(name)  # a ConfigError for a family that is not available
    fam = tuning.family(name)
    try:
        opts = dict(options)
        kw = {arg: opts[k] for k, arg in _AISMC_OPTIONS if k in opts}
        if "mode" in opts:
            kw["mode"] = opts["mode"]
        if span is not None:
            kw["span"] = span
        if fam.accepts("seed"):
            kw["seed"] = seed
        if plant_inputs is not None:
            kw.update(plant_inputs)
        elif plant is not None and fam.plant_inputs is not None:
            kw.update(fam.plant_inputs(plant, fs=fs, span=span, seed=seed))
        gains = fam.design_gains(model, fs=fs, **kw)
    except PiezostageError as exc:
        return key, None, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"
    return key, gains, time.perf_counter() - t0, None


def _designed_note(key: tuple, err) -> str:
    """the progress line of a finished design (:func:`_design_task`'s key and error message)"""
    return f"designed {key[0]}" + (f" (failed: {err})" if err else "")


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
    force, proxied = coupling_proxy(config, exp, stage)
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
                               fs=config.fs, substeps=config.substeps, seed=exp.seed, external_force=force)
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
            if stage.realism.contact_stiffness > 0:
                rec.update(contact_metrics(res.t, res.r[:, j], res.x[:, j], t_start=exp.t_window,
                                           x_contact=stage.realism.contact_position))
            if stage.realism.payload_mass > 0:  # the moving mass relative to the stage's own (true) mass
                rec["payload_kg"] = stage.realism.payload_mass
                rec["mass_factor"] = (p.m + stage.realism.payload_mass) / p.m
            rec["duration_s"] = exp.duration
            rec["seed"] = exp.seed
            if proxied.get(a):  # METHOD §6.5 item 8: the coupled axes that were not simulated, by their reference
                rec["coupling_proxy"] = proxied[a]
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


def coupling_proxy(config: SuiteConfig, exp: ExperimentConfig, stage) -> tuple:
    """(external force (n_steps, n_axes) [N] or None, axis -> [proxied axes]): the cross-coupling of
    METHOD §6.5 item 8 for the axes ``exp`` does not simulate, with each such axis's reference as the
    proxy of its displacement: force on axis i = kappa_ij k_i r_j(t) (the stage's coupling matrix,
    the true stiffness). r_j is the experiment's reference a quarter period later for a sine (METHOD
    §6.1: Y phase-shifted by 90 degrees), the same reference otherwise. None when
    ``plant.coupling_proxy`` is off or nothing couples in."""
    from ..models.twin import AXES

    if not config.plant.coupling_proxy:
        return None, {}
    kap = stage.coupling_matrix()
    n = int(round(exp.duration * config.fs))
    t = np.arange(n) / config.fs
    force = np.zeros((n, len(exp.axes)))
    proxied = {}
    for i, a in enumerate(exp.axes):
        ia = AXES.index(a)
        k_true = stage.true_params(a).k
        for b in AXES:
            if b in exp.axes or kap[ia, AXES.index(b)] == 0.0:
                continue
            phase = exp.phase.get(a, 0.0) + (np.pi / 2 if exp.reference.kind == "sine" else 0.0)
            force[:, i] += kap[ia, AXES.index(b)] * k_true * np.asarray(exp.reference.signal(phase)(t), dtype=float)
            proxied.setdefault(a, []).append(b)
    return (force, proxied) if proxied else (None, {})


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
    compare: dict | None = None
    """metrics.json's "compare" (the ``[compare]`` phase), None when the suite asks for none"""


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
    from .._threads import one_blas_thread

    with pio.folder_lock(out, what="output folder"), one_blas_thread():  # small problems: one BLAS thread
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

    if jobs > 1:
        (ident, fig_files, gains, done, loops, learning, outcomes, robustness,
         compare) = _parallel_phases(config, folder, keys, jobs, progress, figures, timings)
        designs = _write_designs(folder, keys, gains, done)
    else:
        ident, fig_files, gains, done, designs, loops, learning, outcomes = _serial_phases(config, folder, keys,
                                                                                           progress, figures, timings)
        # every controller kind on the same uncertain plants (issue 10)
        robustness = _robustness_task(config, keys, gains, ident.model, folder, figures, fig_files, timings, progress)
        # METHOD as written, side by side (issue 11 item 8)
        t0 = time.perf_counter()
        compare = compare_phase(config, ident, progress)
        if compare is not None:
            timings["compare_s"] = time.perf_counter() - t0

    # 5. report
    t0 = time.perf_counter()
    records = _sorted_records(config, outcomes)
    metrics_path = pio.write_json(folder / "metrics.json",
                                  _metrics_doc(config, records, ident.summary, "complete", loops, learning=learning,
                                               robustness=robustness, compare=compare))
    if figures and jobs == 1:  # a parallel study drew them on the workers
        fig_files.extend(_summary_figure(which, records, _traces(outcomes), folder)
                         for which in _summary_figures(records, outcomes))
    timings["figures_report_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_all
    from ..reports.provenance import run_environment

    run_info = {
        **run_environment(), "command": "reproduce", "quick": config.quick, "jobs": jobs,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(time.time() - timings["total_s"])),
        "config": config.to_dict(),
        "seeds": {"study": config.seed, "identification": config.identification.seed,
                  "phases": _phase_seeds(config), "experiments": {e.name: e.seed for e in config.experiments}},
        "timings": timings, "designs": designs,
    }
    pio.write_json(folder / "run.json", _jsonable(run_info))
    from ..reports.report import write_report

    report_path = write_report(folder,
                               metrics=_metrics_doc(config, records, ident.summary, "complete", loops, learning=learning,
                                                    robustness=robustness, compare=compare),
                               run=_jsonable(run_info), figures=[Path(f).name for f in fig_files])
    timings["total_s"] = time.perf_counter() - t_all
    progress.advance("report written")
    return StudyResult(records=records, identification=ident.summary, designs=designs, timings=timings,
                       figures=fig_files, out=folder, metrics_path=metrics_path, report_path=report_path,
                       compare=compare)


#: the column id and label of the extra AISMC column of each design variant ([compare] aismc_variant)
VARIANT_COLUMNS = {"as-written": ("aismc-as-written", "AISMC as written (METHOD §3.8)"),
                   "robust": ("aismc-robust", "AISMC, robust variant")}


def _designed(config: SuiteConfig, model, progress, what: str) -> tuple[dict, dict]:
    """design every key of ``config``'s experiments from ``model`` (as the study does): (gains, key label ->
    error or None)"""
    keys = list(dict.fromkeys(_design_key(n, e, a) for e in config.experiments for n in e.controllers for a in e.axes))
    plant = config.stage()
    dseed = derived_seed(config.seed, "design")
    gains, errors = {}, {}
    for k in keys:
        key, g, _, err = _design_task(k, model, config.fs, plant, dseed)
        gains[key] = g
        errors[_design_label(key)] = err
        progress.note(f"{what}: {_designed_note(key, err)}")
    return gains, errors


def _run_all(config: SuiteConfig, gains: dict, progress, what: str) -> list:
    records = []
    for e in config.experiments:
        records.extend(run_experiment(config, e, gains, None, figures=False).records)
        progress.note(f"{what}: {e.name}")
    return records


def compare_phase(config: SuiteConfig, ident, progress=None) -> dict | None:
    """the ``[compare]`` phase: metrics.json's "compare" (None when the suite asks for nothing).

    ``aismc_variant``: the AISMC designed with that variant (from the study's design model, with each
    experiment's own AISMC options) and run through every experiment the AISMC runs, on the same plant
    and noise draw; its records carry the column id (:data:`VARIANT_COLUMNS`) as ``controller`` and
    ``"family": "aismc"``. ``design_model``: every controller designed from the other design model (the
    plant's nominal parameters, or a model identified as the study does) and run through
    ``[compare] experiments`` (under --quick: those of the quick suite). The two parts are independent
    (:func:`_compare_variant`, :func:`_compare_design_model`): ``reproduce --jobs N`` runs them as two
    tasks."""
    return _compare_doc(config, _compare_variant(config, ident.model, progress), _compare_design_model(config, progress))


def _compare_doc(config: SuiteConfig, variant, design_model) -> dict | None:
    """metrics.json's "compare" from its two parts (None: the suite asks for neither)"""
    cmp = config.compare
    if cmp.aismc_variant is None and cmp.design_model is None:
        return None
    out = {}
    if cmp.aismc_variant is not None:
        out["aismc_variant"] = variant
    if cmp.design_model is not None:
        out["design_model"] = design_model
    return out


def _compare_variant(config: SuiteConfig, model, progress=None) -> dict | None:
    """``[compare] aismc_variant``'s entry (None when not asked): the variant designed from ``model``"""
    cmp = config.compare
    if cmp.aismc_variant is None:
        return None
    progress = progress or NullProgress()
    column, label = VARIANT_COLUMNS[cmp.aismc_variant]
    exps = tuple(e.model_copy(update={"controllers": ("aismc",),
                                      "aismc": e.aismc.model_copy(update={"variant": cmp.aismc_variant})})
                 for e in config.experiments if "aismc" in e.controllers)
    sub = config.model_copy(update={"experiments": exps})
    gains, errors = _designed(sub, model, progress, label)
    records = _run_all(sub, gains, progress, label)
    for r in records:
        r.update(controller=column, family="aismc", variant=cmp.aismc_variant)
    return {"variant": cmp.aismc_variant, "column": column, "label": label,
            "design_model": config.design_model, "records": records,
            "designs": {k: {"error": err, "gains": _gains_summary(g)}
                        for (k, err), g in zip(errors.items(), gains.values())}}


def _compare_design_model(config: SuiteConfig, progress=None) -> dict | None:
    """``[compare] design_model``'s entry (None when not asked): every controller designed from the other
    design model (it needs nothing of the study's own identification)"""
    if config.compare.design_model is None:
        return None
    progress = progress or NullProgress()
    sub = _compare_design_model_suite(config)
    if sub is None:
        return _compare_design_model_entry(config, None, {}, {}, progress)
    other = identify(sub, _Recorder())
    gains, errors = _designed(sub, other.model, progress, _compare_design_model_what(config))
    return _compare_design_model_entry(config, sub, gains, errors, progress)


def _compare_design_model_suite(config: SuiteConfig) -> SuiteConfig | None:
    """the suite ``[compare] design_model`` runs: its experiments, with the other design model (None: no
    experiment to run)"""
    cmp = config.compare
    names = set(cmp.experiments or [e.name for e in config.experiments])
    exps = tuple(e for e in config.experiments if e.name in names)
    if not exps:
        return None
    return config.model_copy(update={"experiments": exps,
                                     "study": config.study.model_copy(update={"design_model": cmp.design_model})})


def _compare_design_model_what(config: SuiteConfig) -> str:
    return f"designed from the {config.compare.design_model} model"


def _compare_design_model_entry(config: SuiteConfig, sub, gains: dict, errors: dict, progress) -> dict:
    """the entry of ``[compare] design_model`` from its designs (``gains``, ``errors`` in design-key order):
    their experiments run on ``sub`` (:func:`_compare_design_model_suite`)"""
    cmp = config.compare
    entry = {"design_model": cmp.design_model, "experiments": [e.name for e in (sub.experiments if sub else ())],
             "of": config.design_model, "records": []}
    if sub is not None:
        entry["records"] = _run_all(sub, gains, progress, _compare_design_model_what(config))
        entry["designs"] = errors
    return entry


def _compare_model_task(sub: SuiteConfig):
    """the design model of ``[compare] design_model`` on a worker (its designs then run as design tasks)"""
    return identify(sub, _Recorder()).model


def _compare_run_task(config: SuiteConfig, sub: SuiteConfig, gains: dict, errors: dict):
    """the experiments of ``[compare] design_model`` once its designs are done: (part, entry, progress calls)"""
    rec = _Recorder()
    return "design_model", _compare_design_model_entry(config, sub, gains, errors, rec), rec.calls


def _compare_task(part: str, config: SuiteConfig, model=None):
    """one part of the compare phase on a worker: (part, entry, progress calls)"""
    rec = _Recorder()
    entry = _compare_variant(config, model, rec) if part == "variant" else _compare_design_model(config, rec)
    return part, entry, rec.calls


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


def _robustness_designs(config: SuiteConfig, keys: list, gains: dict) -> dict:
    """controller kind -> the gains the robustness phase runs (the multi experiment's design of each kind)"""
    return {kind: g for kind, (_, g) in _phase_designs(config, keys, gains, _reference_experiment(config)).items()}


def _robustness_of(config: SuiteConfig, designs: dict, model, progress=None) -> dict:
    """:func:`~piezostage.experiments.robustness.robustness_phase` of ``designs`` with the suite's set,
    draws and seed"""
    from .robustness import robustness_phase

    rc = config.robustness
    return robustness_phase(designs, config.stage(), uncertainty=rc.uncertainty, design_model=model,
                            draws=rc.quick_draws if config.quick else rc.draws,
                            seed=rc.seed if rc.seed is not None else derived_seed(config.seed, "robustness"),
                            progress=progress)


def _robustness_kind_task(config: SuiteConfig, kind: str, gains, model):
    """the robustness phase of one controller kind on a worker: (kind, its entry, progress calls). The
    draws depend on (seed, draw) only, so each kind alone meets the plants it meets in the whole phase."""
    rec = _Recorder()
    out = _robustness_of(config, {kind: gains}, model, rec)
    return kind, out, rec.calls


def _robustness_merge(parts: dict, order) -> dict:
    """the phase's entry from the entries of its kinds (``order``: the kinds in the phase's order)"""
    order = list(order)
    out = dict(parts[order[0]])
    out["controllers"] = {kind: parts[kind]["controllers"][kind] for kind in order}
    return out


def _robustness_figure(out: dict, folder: Path) -> Path:
    from ..reports import experiment_figures as ef
    from ..reports.robustness_figures import robustness_cdf_figure

    return robustness_cdf_figure(out, ef.figure_path(folder, "robustness-cdf"))


def _robustness_task(config, keys, gains, model, folder, figures, fig_files, timings, progress=None):
    """the robustness phase (``[robustness]``, off unless the suite turns it on): metrics.json's
    "robustness" (None when off); its figure is appended to ``fig_files``"""
    if not config.robustness.enabled:
        return None
    t0 = time.perf_counter()
    out = _robustness_of(config, _robustness_designs(config, keys, gains), model, progress)
    if figures:
        fig_files.append(_robustness_figure(out, folder))
    timings["robustness_s"] = time.perf_counter() - t0
    return out


def _write_designs(folder: Path, keys: list, gains: dict, done: dict) -> dict:
    """write designs.json (gains of every design key); return run.json's designs (seconds, error)"""
    designs, design_results = {}, {}
    for key in keys:
        secs, err = done[key]
        designs[_design_label(key)] = {"controller": key[0], "seconds": secs, "error": err}
        design_results[_design_label(key)] = {"controller": key[0], "error": err, "gains": _gains_summary(gains[key])}
    pio.write_json(folder / "designs.json", _jsonable(design_results))
    return designs


def _traces(outcomes: dict) -> dict:
    """experiment -> controller -> its transient trace (the experiments that keep one)"""
    return {name: oc.trace for name, oc in outcomes.items() if oc.trace}


def _summary_figures(records: list, outcomes: dict) -> list:
    """the figures over all experiments the study draws, in the report's order"""
    from ..reports.robustness_figures import payload_points

    return (["comparison"] + (["transient"] if _traces(outcomes) else [])
            + (["payload-sweep"] if any(len(v) > 1 for v in payload_points(records).values()) else []))


def _summary_figure(which: str, records: list, traces: dict, folder: Path) -> Path:
    """one figure over all experiments (``which``: one of :func:`_summary_figures`) from the study's records
    and transient traces"""
    from ..reports import experiment_figures as ef

    path = ef.figure_path(folder, which)
    if which == "comparison":
        return ef.comparison_figure(records, path)
    if which == "transient":
        return ef.transient_figure(traces, path)
    from ..reports.robustness_figures import payload_sweep_figure

    return payload_sweep_figure(records, path)


def _identification_figures(config: SuiteConfig, records: dict, folder: Path) -> list:
    """the paper's Figs. 2-3: each record measured vs the identified model"""
    from ..reports import experiment_figures as ef

    ic = config.identification
    files = []
    for name, r in records.items():
        role = "fitted" if name == ic.design_record else f"validation; model fitted to {ic.design_record}"
        files.append(ef.identification_figure(
            r["t"], r["u"], r["y"], r["y_model"], ef.figure_path(folder, f"identification-{name}"),
            title=f"{name} on the plant: measured vs identified {ic.family} model ({role})"))
    return files


def _experiment_note(oc) -> str:
    best = [r for r in oc.records if r.get("e_rms_permille") is not None and r["controller"] == "aismc"]
    return f"{oc.name}" + (f" (AISMC {best[0]['e_rms_permille']:.2f} per mille)" if best else "")


def _serial_phases(config, folder, keys, progress, figures, timings) -> tuple:
    """identification, designs, loops and experiments one after the other (``jobs = 1``)"""
    from .loops import loop_phase

    t0 = time.perf_counter()
    ident = identify(config, progress)  # everything else depends on it
    fig_files = _identification_figures(config, ident.records, folder) if figures and ident.records else []
    timings["identification_s"] = time.perf_counter() - t0
    timings["identification_fit_s"] = ident.fit_s

    t0 = time.perf_counter()
    gains, done = {}, {}
    plant = config.stage()
    dseed = derived_seed(config.seed, "design")
    for k in keys:
        key, g, secs, err = _design_task(k, ident.model, config.fs, plant, dseed)
        gains[key] = g
        done[key] = (secs, err)
        progress.advance(_designed_note(key, err))
    designs = _write_designs(folder, keys, gains, done)
    timings["design_s"] = time.perf_counter() - t0

    # each design's loop on the plant, linearised (and measured, unless quick)
    t0 = time.perf_counter()
    loops, loop_figs = loop_phase({_design_label(k): (k[0], gains[k]) for k in keys}, plant, folder,
                                  measure=not config.quick, figures=figures, seed=derived_seed(config.seed, "loops"),
                                  progress=progress)
    fig_files.extend(loop_figs)
    timings["loops_s"] = time.perf_counter() - t0

    # a learned feedforward on top of each controller kind (issue 12)
    t0 = time.perf_counter()
    learning, learning_figs = _learning_task(config, keys, gains, ident.model, plant, folder, figures, progress)
    fig_files.extend(learning_figs)
    timings["learning_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    outcomes = {}
    for e in config.experiments:
        oc = run_experiment(config, e, {k: gains[k] for k in keys}, folder, figures)
        outcomes[oc.name] = oc
        fig_files.extend(oc.figures)
        pio.write_json(folder / "metrics.json", _metrics_doc(config, _sorted_records(config, outcomes),
                                                             ident.summary, "partial", loops, learning=learning))
        progress.advance(_experiment_note(oc))
    timings["experiments_s"] = time.perf_counter() - t0
    timings["experiment_s"] = {name: oc.seconds for name, oc in outcomes.items()}
    return ident, fig_files, gains, done, designs, loops, learning, outcomes


def _learning_task(config, keys, gains, model, plant, folder, figures, progress=None) -> tuple:
    """the learning phase: (metrics.json's "learning", figure files)"""
    from .learning_phase import learning_phase

    multi_exp = _reference_experiment(config)
    return learning_phase(_phase_designs(config, keys, gains, multi_exp), model, plant, folder,
                          multi=multi_exp.signals()["x"] if multi_exp is not None else None, fs=config.fs,
                          quick=config.quick, figures=figures, seed=derived_seed(config.seed, "learning"),
                          substeps=config.substeps, progress=progress)


class _Recorder:
    """progress sink of a worker task: the calls are replayed on the study's progress when it is done"""

    def __init__(self):
        self.calls = []

    def start(self, total: int) -> None:
        pass

    def advance(self, description: str) -> None:
        self.calls.append(("advance", description))

    def note(self, description: str) -> None:
        self.calls.append(("note", description))


def _identify_task(config: SuiteConfig):
    rec = _Recorder()
    return identify(config, rec), rec.calls


def _phase_seeds(config: SuiteConfig) -> dict:
    """the seeds the phases after the identification derive from the study's (as the phases use them)"""
    rc = config.robustness
    return {"design": derived_seed(config.seed, "design"), "loops": derived_seed(config.seed, "loops"),
            "learning": derived_seed(config.seed, "learning"),
            "robustness": rc.seed if rc.seed is not None else derived_seed(config.seed, "robustness")}


def _loop_task(label: str, kind: str, gains, plant, folder: Path, measure: bool, figures: bool, seed: int):
    """the loop phase of one design (``loop_phase`` over that design alone, with its seed in the study)"""
    from .loops import loop_phase

    return loop_phase({label: (kind, gains)}, plant, folder, measure=measure, figures=figures, seed=seed)


#: the order in which a parallel study runs the tasks that are ready (lower first): what the other tasks wait
#: for, then the long tasks, the short ones last; the figures over all experiments as soon as they are ready
#: (the last experiment is what they wait for), the figures nothing waits for at the very end (they fill the
#: workers while those run)
_TASK_RANKS = {"identification": 0, "inputs": 1, ("compare", "model"): 1, "design": 2, "compare-design": 3,
               ("compare", "design_model"): 3, "learning": 4,
               "figures": 4, "loop": 5, "robustness": 6, ("compare", "variant"): 6, "experiment": 7,
               ("figures", "identification"): 9, ("figures", "robustness"): 9}


def _task_rank(tag: tuple) -> int:
    return _TASK_RANKS[tag[:2]] if tag[:2] in _TASK_RANKS else _TASK_RANKS[tag[0]]


def _parallel_phases(config, folder, keys, jobs, progress, figures, timings) -> tuple:
    """identification, designs, loops, experiments, learning, robustness and compare on ``jobs`` worker
    processes, each task started as soon as what it needs is done: the plant's design records and the
    compare phase's other design model and its designs (one task each) beside the fit, the identification
    figures and the AISMC variant beside the designs, an experiment as soon as its own designs are done, the
    loops beside the experiments, the learning phase and the robustness phase (one task per controller kind)
    once every design is done (queued after the experiments whose designs are done), the figures over all
    experiments once they are done (beside the robustness tasks) and the robustness figure once its
    kinds are done: the study's process only schedules and writes the report. Every task is the
    function the serial study runs, with the same inputs and seeds, so the numbers are those of
    ``jobs = 1``."""
    plant = config.stage()
    dseed = derived_seed(config.seed, "design")
    lseed = derived_seed(config.seed, "loops")
    t_start = time.perf_counter()
    ident, model_ready = None, False
    learning, learning_figs = None, []
    inputs, gains, done = {}, {}, {}
    ident_figs, loop_results, outcomes, looped = [], {}, {}, set()
    needs = {e.name: list(dict.fromkeys(_design_key(n, e, a) for n in e.controllers for a in e.axes))
             for e in config.experiments}
    submitted, t_phase = set(), {}
    rob_parts, rob_kinds, cmp_parts = {}, None, {}
    robustness, summary_figs, rob_fig = None, {}, []
    futures, ready, order = {}, [], itertools.count()
    # [compare] design_model: its model, then each of its designs as a task (they fill the workers while the
    # fit runs), then its experiments
    cmp_sub = _compare_design_model_suite(config) if config.compare.design_model is not None else None
    cmp_keys = [] if cmp_sub is None else list(dict.fromkeys(
        _design_key(n, e, a) for e in cmp_sub.experiments for n in e.controllers for a in e.axes))
    cmp_designs = {}
    # the fit first, in a process of its own forked now: it needs nothing of what _preload imports, which the
    # workers forked after it then share instead of each importing it again (about 2 s of CPU each)
    first = _pool(1)
    pools = [first]
    try:
        fit = first.submit(_identify_task, config)
        futures[fit] = ("identification",)
        _preload(config, figures)
        pool = _pool(jobs)
        pools.append(pool)
    except BaseException:
        for p in pools:
            _stop_workers(p)
            p.shutdown(wait=True, cancel_futures=True)
        raise

    def submit(tag, fn, *args):
        """queue a task whose inputs are ready (:func:`feed` hands it to a worker in rank order)"""
        heapq.heappush(ready, (_task_rank(tag), next(order), tag, fn, args))

    def feed():
        """a task for every idle worker, the first by rank: only ``jobs`` tasks are in the pool at a time, so
        a task that becomes ready runs before lower-ranked ones queued earlier"""
        while ready and len(futures) - (fit in futures) < jobs:
            _, _, tag, fn, args = heapq.heappop(ready)
            futures[pool.submit(fn, *args)] = tag

    def rob_designs():
        nonlocal rob_kinds
        designs = _robustness_designs(config, keys, gains)
        rob_kinds = list(designs)
        return designs

    def loops_so_far():
        return [entry for i in sorted(loop_results) for entry in loop_results[i][0]]

    def schedule():
        """submit every task whose inputs are ready"""
        if model_ready:
            for k in keys:
                if k in inputs and ("design", k) not in submitted:
                    submitted.add(("design", k))
                    submit(("design", k), _design_task, k, ident.model, config.fs, plant, dseed, inputs[k])
        for kind in dict.fromkeys(k[0] for k in keys):  # the loop of a kind: its first design that worked
            if kind in looped:
                continue
            for i, k in enumerate(keys):
                if k[0] != kind:
                    continue
                if k not in done:
                    break
                if gains[k] is not None:
                    looped.add(kind)
                    t_phase.setdefault("loops", time.perf_counter())
                    submit(("loop", i), _loop_task, _design_label(k), kind, gains[k], plant, folder,
                           not config.quick, figures, lseed + i)
                    break
        for e in config.experiments:
            if ("experiment", e.name) not in submitted and all(k in done for k in needs[e.name]):
                submitted.add(("experiment", e.name))
                t_phase.setdefault("experiments", time.perf_counter())
                submit(("experiment", e.name), run_experiment, config, e, {k: gains[k] for k in needs[e.name]},
                       folder, figures)
        if model_ready and len(done) == len(keys) and "learning" not in submitted:
            submitted.add("learning")
            t_phase["learning"] = time.perf_counter()
            submit(("learning",), _learning_task, config, keys, gains, ident.model, plant, folder, figures)
            if config.robustness.enabled:  # after the experiments: the figures over them run beside these
                t_phase["robustness"] = time.perf_counter()
                for kind, g in rob_designs().items():
                    submit(("robustness", kind), _robustness_kind_task, config, kind, g, ident.model)
        if model_ready and config.compare.aismc_variant is not None and "compare-variant" not in submitted:
            submitted.add("compare-variant")
            submit(("compare", "variant"), _compare_task, "variant", config, ident.model)

    try:
        from .. import tuning

        for k in keys:  # the open-loop design records on the plant need no model: beside the fit
            if tuning.family(k[0]).plant_inputs is None:
                inputs[k] = {}
            else:
                submit(("inputs", k), _plant_inputs_task, k, config.fs, plant, dseed)
        t_phase["compare"] = time.perf_counter()
        if config.compare.design_model is not None:  # needs nothing of the study's identification
            if cmp_keys:
                submit(("compare", "model"), _compare_model_task, cmp_sub)
            else:
                submit(("compare", "design_model"), _compare_task, "design_model", config)
        feed()
        while futures:
            finished, _ = wait(list(futures), return_when=FIRST_COMPLETED)
            for f in finished:
                tag = futures.pop(f)
                result = f.result()
                now = time.perf_counter()
                if tag[0] == "identification":
                    first.shutdown(wait=False)
                    ident, calls = result
                    for how, text in calls:
                        getattr(progress, how)(text)
                    model_ready = True
                    timings["identification_s"] = now - t_start
                    timings["identification_fit_s"] = ident.fit_s
                    if figures and ident.records:
                        submit(("figures", "identification"), _identification_figures, config, ident.records,
                               folder)
                elif tag[0] == "inputs":
                    inputs[result[0]] = result[1]
                elif tag[0] == "design":
                    key, g, secs, err = result
                    gains[key] = g
                    done[key] = (secs, err)
                    progress.advance(_designed_note(key, err))
                    if len(done) == len(keys):
                        timings["design_s"] = now - t_start - timings["identification_s"]
                elif tag == ("figures", "identification"):
                    ident_figs = result
                elif tag == ("figures", "robustness"):
                    rob_fig = [result]
                    timings["robustness_s"] = now - t_phase["robustness"]
                elif tag[0] == "figures":
                    summary_figs[tag[1]] = result
                elif tag[0] == "learning":
                    learning, learning_figs = result
                    timings["learning_s"] = now - t_phase["learning"]
                elif tag == ("compare", "model"):
                    cseed = derived_seed(cmp_sub.seed, "design")
                    for k in cmp_keys:
                        submit(("compare-design", k), _design_task, k, result, cmp_sub.fs, cmp_sub.stage(), cseed)
                elif tag[0] == "compare-design":
                    key, g, _, err = result
                    cmp_designs[key] = (g, err)
                    progress.note(f"{_compare_design_model_what(config)}: {_designed_note(key, err)}")
                    if len(cmp_designs) == len(cmp_keys):  # in the order the serial study designs them
                        submit(("compare", "design_model"), _compare_run_task, config, cmp_sub,
                               {k: cmp_designs[k][0] for k in cmp_keys},
                               {_design_label(k): cmp_designs[k][1] for k in cmp_keys})
                elif tag[0] in ("robustness", "compare"):
                    part, entry, calls = result
                    for how, text in calls:
                        getattr(progress, how)(text)
                    (rob_parts if tag[0] == "robustness" else cmp_parts)[part] = entry
                    timings[f"{tag[0]}_s"] = now - t_phase[tag[0]]
                    if tag[0] == "robustness" and len(rob_parts) == len(rob_kinds):
                        robustness = _robustness_merge(rob_parts, rob_kinds)
                        if figures:
                            submit(("figures", "robustness"), _robustness_figure, robustness, folder)
                elif tag[0] == "loop":
                    loop_results[tag[1]] = result
                    for entry in result[0]:
                        progress.note(f"loop of {entry['design']}")
                    timings["loops_s"] = now - t_phase["loops"]
                else:
                    outcomes[result.name] = result
                    pio.write_json(folder / "metrics.json", _metrics_doc(config, _sorted_records(config, outcomes),
                                                                         ident.summary, "partial", loops_so_far(),
                                                                         learning=learning))
                    progress.advance(_experiment_note(result))
                    timings["experiments_s"] = now - t_phase["experiments"]
                    if figures and len(outcomes) == len(config.experiments):
                        records = _sorted_records(config, outcomes)
                        for which in _summary_figures(records, outcomes):
                            submit(("figures", which), _summary_figure, which, records, _traces(outcomes), folder)
            schedule()
            feed()
    except BaseException:  # Ctrl-C or an error: the workers stop now (their files are complete or absent)
        for p in pools:
            _stop_workers(p)
        raise
    finally:
        for p in pools:
            p.shutdown(wait=True, cancel_futures=True)
    timings.setdefault("design_s", 0.0)
    timings.setdefault("loops_s", 0.0)
    timings.setdefault("learning_s", 0.0)
    timings.setdefault("experiments_s", 0.0)
    timings["experiment_s"] = {e.name: outcomes[e.name].seconds for e in config.experiments if e.name in outcomes}
    fig_files = list(ident_figs)
    for i in sorted(loop_results):
        fig_files.extend(loop_results[i][1])
    fig_files.extend(learning_figs)
    for e in config.experiments:
        if e.name in outcomes:
            fig_files.extend(outcomes[e.name].figures)
    fig_files.extend(rob_fig)
    if figures and outcomes:
        fig_files.extend(summary_figs[which] for which in _summary_figures(_sorted_records(config, outcomes), outcomes))
    compare = _compare_doc(config, cmp_parts.get("variant"), cmp_parts.get("design_model"))
    return ident, fig_files, gains, done, loops_so_far(), learning, outcomes, robustness, compare


def _preload(config: SuiteConfig, figures: bool) -> None:
    """import what the study's tasks import on first use (the study's sub-packages, python-control for the
    PID design and the loop linearisation, matplotlib when there are figures) and load the simulator's
    compiled loops from numba's cache (one period of the plant each) into this process, so that the
    workers forked after it start with them"""
    import control  # noqa: F401 - python-control, imported on first use by the PID design and linearize

    from .. import analysis, identification, learning, scale, tuning  # noqa: F401
    from ..controllers.openloop import OpenLoop
    from ..deploy import measure  # noqa: F401
    from ..deploy.twin import TwinInterface
    from ..simulation import simulate
    from . import learning_phase, loops, robustness  # noqa: F401

    stage = config.stage()
    simulate(stage, excitation=0.0, duration=1.0 / config.fs, fs=config.fs, substeps=config.substeps)
    twin = TwinInterface(stage, fs=config.fs)  # and the measured loops' periods (TwinInterface.lockstep)
    twin.open()
    twin.lockstep(OpenLoop(1.0 / config.fs), np.zeros((1, 3)))

    if figures:
        from ..reports import experiment_figures, frequency_figures, learning_figures, report  # noqa: F401
        from ..reports import robustness_figures  # noqa: F401
        from ..reports.figures import _plt

        _plt()


def _numba_threads_started() -> bool:
    """whether this process has started numba's parallel threading layer (GNU OpenMP, the usual one,
    aborts a forked child that runs a parallel kernel after that)"""
    try:
        from numba.np.ufunc import parallel
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    return bool(getattr(parallel, "_is_initialized", True))


def _pool(jobs: int) -> ProcessPoolExecutor:
    """the study's worker processes: forked (they start at once and share the parent's imports), unless
    this process already runs numba's threads (a Python session that ran a batch before the study):
    then spawned, so they never inherit them (the robustness tasks run the batched, threaded kernel on
    the workers). Not a fork server: its socket lives in the temporary directory, whose path can be
    longer than a Unix socket's address allows."""
    import multiprocessing as mp

    fork = "fork" in mp.get_all_start_methods() and not _numba_threads_started()
    return ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("fork" if fork else "spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.terminate()
        except (OSError, ValueError, AttributeError):
            pass


def _worker_init(parent: int) -> None:
    """a pool worker ends with the run: killed with its parent (Linux: the parent-death signal), so a
    killed run leaves no orphan writing figures into the folder after it (``parent``: the run's pid).
    Ctrl-C is the parent's to handle: it stops the workers (a worker
    interrupted on its own would print a traceback)."""
    import signal
    import sys

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from .._threads import limit_blas_threads

    limit_blas_threads()  # as the study's own process (a spawned worker does not inherit it)
    import numba

    numba.set_num_threads(1)  # the workers are the parallelism: a batch's threads would only contend with them
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
