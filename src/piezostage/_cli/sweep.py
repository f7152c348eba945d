"""``piezostage sweep``: a tuning sweep, a grid of design options, each point designed from a model
and evaluated on the same Monte Carlo set of true plants, locally or on a Dask cluster."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from .common import Axis, fail, late_help, progress
from .design import OLD_CONTROLLER_OPTION, controller_family, controller_help, load_design_model
from .montecarlo import (CHUNK_DRAWS_OPTION, DURATION_OPTION, OVERWRITE_OPTION, RESUME_OPTION, SCHEDULER_OPTION,
                         SEED_OPTION, SPREAD_HELP, SUBSTEPS_OPTION, WINDOW_OPTION, WORKERS_OPTION, check_backend,
                         done_callback)
from .simulate import REFERENCES_HELP, _positive, parse_reference

__all__ = ["register", "parse_grid"]

GRID_HELP = ("NAME=V1,V2,... a keyword of the design function and its values; repeat --grid for more names (the "
             "grid is their Cartesian product). aismc (design_aismc): bandwidth [Hz], a [1/s], p_o [rad/s], rho_l, "
             "zeta, mode (lqr|fixed-time), ...; pid (design_pid): crossover [Hz], ...; smc, smc-pi: bandwidth [Hz], ...")
STATISTICS = ("mean", "q50", "q95", "q99", "max")


def _value(text: str):
    """a grid value: a number where it reads as one, else the text (e.g. a mode name)"""
    try:
        v = float(text)
    except ValueError:
        return text
    if not math.isfinite(v):
        raise fail(f"--grid value {text!r} is not a finite number")
    return v


def parse_grid(items: list[str]) -> dict:
    """``["bandwidth=300,400", "a=2500"]`` -> ``{"bandwidth": [300.0, 400.0], "a": [2500.0]}``"""
    grid = {}
    for item in items:
        name, sep, values = item.partition("=")
        name = name.strip()
        if not sep or not name.isidentifier():
            raise fail(f"--grid {item!r}: expected NAME=V1,V2,... with NAME a design option, e.g. bandwidth=300,400,500")
        if name in grid:
            raise fail(f"--grid names {name!r} twice; give all its values in one --grid {name}=V1,V2,...")
        vals = [v.strip() for v in values.split(",")]
        if not values.strip() or any(not v for v in vals):
            raise fail(f"--grid {item!r}: expected comma-separated values after '=', e.g. {name}=300,400,500")
        grid[name] = [_value(v) for v in vals]
    return grid


def sweep_cmd(
    model: str = typer.Argument(..., metavar="MODEL.json|twin",
                                help="design model: identified model written by 'piezostage identify', or 'twin'"),
    family: str = typer.Option(None, "--family", help="controller family to design at every point"),
    grid: list[str] = typer.Option(..., "--grid", help=GRID_HELP),
    out: Path = typer.Option(..., "--out", help="study folder: spec.json, chunks/, sweep.csv, draws.csv, summary.json"),
    reference: str = typer.Option("multi", "--reference", help="reference: " + REFERENCES_HELP),
    fs: float = typer.Option(20000.0, "--fs", help="sampling rate of the designs [Hz], 1e3 to 1e5"),
    spread: str = typer.Option(None, "--spread", help="evaluate every point on --draws true plants with these "
                               "spreads (default: the twin's nominal plant only); " + SPREAD_HELP),
    draws: int = typer.Option(None, "--draws", help="true plants per point (default 1 without --spread, 32 with)"),
    seed: int = SEED_OPTION,
    duration: float = DURATION_OPTION,
    window: float = WINDOW_OPTION,
    axis: Axis = typer.Option(Axis.x, "--axis", help="twin axis to design for and to simulate"),
    ideal: bool = typer.Option(False, "--ideal", help="evaluate on the bare model of Eq. (1)-(6) instead of the full twin"),
    substeps: int = SUBSTEPS_OPTION,
    metric: str = typer.Option("e_max_permille", "--metric", help="what 'best' minimises: e_rms_permille, "
                               "e_max_permille, e_rms_nm or e_max_nm"),
    statistic: str = typer.Option("q95", "--statistic", help="over the draws: " + ", ".join(STATISTICS)),
    scheduler: str = SCHEDULER_OPTION,
    workers: int = WORKERS_OPTION,
    chunk_draws: int = CHUNK_DRAWS_OPTION,
    resume: bool = RESUME_OPTION,
    overwrite: bool = OVERWRITE_OPTION,
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    old_controller: str = OLD_CONTROLLER_OPTION,
):
    """Tuning sweep: design at every grid point, evaluate on the same true plants, print the best point.

    sweep.csv: one row per point (grid values, design status, failed draws, mean/q95/max of each metric).
    """
    from ..errors import ParameterError
    from ..models.twin import digital_twin
    from ..scale import Uncertainty, grid_points, sweep
    from ..tuning import Designer

    if not (math.isfinite(fs) and 1e3 <= fs <= 1e5):
        raise fail(f"--fs must be a sampling rate within [1000, 100000] Hz, got {fs!r}")
    duration = _positive("duration", duration, 1e-4, 3600.0)
    if statistic not in STATISTICS:
        raise fail(f"--statistic must be one of {', '.join(STATISTICS)}, got {statistic!r}")
    if metric not in ("e_rms_permille", "e_max_permille", "e_rms_nm", "e_max_nm"):
        raise fail(f"--metric must be e_rms_permille, e_max_permille, e_rms_nm or e_max_nm, got {metric!r}")
    if draws is None:
        draws = 32 if spread else 1
    if not 1 <= draws <= 10_000_000:
        raise fail(f"--draws must be an integer within [1, 10000000], got {draws}")
    if draws > 1 and not spread:
        raise fail(f"--draws {draws} without --spread would run the same nominal plant {draws} times; give --spread "
                   "(e.g. m=0.1,k=0.1) or drop --draws")
    fam = controller_family(family, old_controller)
    check_backend(scheduler, workers)
    points = grid_points(parse_grid(grid))
    ref = parse_reference(reference)
    unc = None
    if spread:
        try:
            unc = Uncertainty.parse(spread)
        except ParameterError as exc:
            raise fail(f"--spread {spread!r}: {exc}") from None
    m = load_design_model(model)
    kind = fam.name
    designer = Designer(kind=kind, model=m, fs=fs, fixed={"axis": axis.value} if fam.accepts("axis") else {})
    with progress(f"{len(points)} {kind} designs x {draws} draws", len(points) * draws, enabled=not quiet) as adv:
        res = sweep(designer, points, reference=ref, duration=duration, uncertainty=unc, draws=draws, seed=seed,
                    plant=digital_twin(ideal=ideal), axis=axis.value, fs=fs, substeps=substeps, window=window,
                    chunk_draws=chunk_draws, backend=scheduler, workers=workers, out=out, resume=resume,
                    overwrite=overwrite, progress=done_callback(adv))
    names = list(points[0])
    typer.echo(f"{'point':>5}  " + "".join(f"{n:>12}" for n in names)
               + f"{'failed':>8}{'e_rms mean':>12}{'e_max q95':>12}{'e_max max':>12}  [per mille]")
    for i, p in enumerate(res.points):
        s = res.point_summary(i)
        vals = "".join(f"{p[n]:>12.5g}" if isinstance(p[n], float) else f"{p[n]!s:>12}" for n in names)
        if s is None:
            typer.echo(f"{i:>5}  {vals}  design failed: {res.design_status[i]}")
            continue
        rms, mx = s["metrics"]["e_rms_permille"], s["metrics"]["e_max_permille"]
        stats = (f"{rms['mean']:>12.4g}{mx['q95']:>12.4g}{mx['max']:>12.4g}" if rms is not None
                 else f"{'-':>12}{'-':>12}{'-':>12}")
        typer.echo(f"{i:>5}  {vals}{s['n_failed']:>8}{stats}")
    try:
        b = res.best(metric, statistic)
    except ParameterError as exc:
        typer.echo(f"no best point: {exc}")
    else:
        typer.echo(f"best point by {statistic} of {metric}: {b} {res.points[b]}")
    folder = Path(out)
    typer.echo(f"wrote {folder / 'sweep.csv'}, {folder / 'draws.csv'}, {folder / 'summary.json'}")


def register(app: typer.Typer) -> None:
    app.command("sweep", cls=late_help(family=lambda: controller_help("controller family to design at every point")))(
        sweep_cmd)
