"""``piezostage monte-carlo``: the robustness of a designed controller on N true plants drawn around
the twin's nominal model, locally or on a Dask cluster (``--scheduler``)."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import Axis, fail, old_command, progress
from .simulate import REFERENCES_HELP, _positive, parse_reference

__all__ = ["register"]


# the options and checks every study command shares (monte-carlo, sweep)
SEED_OPTION = typer.Option(0, "--seed", help="seed of the parameter draws and the sensor noise")
DURATION_OPTION = typer.Option(0.5, "--duration", help="simulated time per draw [s]")
WINDOW_OPTION = typer.Option(None, "--window", help="evaluation window at the end of the run [s] (default: last half)")
SUBSTEPS_OPTION = typer.Option(10, "--substeps", help="RK4 steps per sample period")
SCHEDULER_OPTION = typer.Option("local", "--scheduler", help="'local' or a Dask scheduler address (tcp://host:8786)")
WORKERS_OPTION = typer.Option(1, "--workers", help="local: number of processes (1 = this process, numba threads)")
CHUNK_DRAWS_OPTION = typer.Option(32, "--chunk-draws", help="draws per task (the unit stored and distributed)")
RESUME_OPTION = typer.Option(False, "--resume", help="continue the study in --out (skips completed chunks)")
OVERWRITE_OPTION = typer.Option(False, "--overwrite", help="start the study in --out again")


def check_backend(scheduler: str, workers: int) -> None:
    if not 1 <= workers <= 1024:
        raise fail(f"--workers must be an integer within [1, 1024], got {workers}")
    if workers > 1 and scheduler != "local":
        raise fail("--workers applies to --scheduler local; a Dask cluster has its own workers")


def done_callback(advance):
    """a study's ``progress(done, total)`` callback driving a progress bar's ``advance(amount)``"""
    last = [0]

    def cb(done, total):
        advance(done - last[0])
        last[0] = done

    return cb


SPREAD_HELP = ("relative spreads NAME=VALUE[:normal|:uniform], comma separated (normal = relative std, truncated at "
               "3 sigma and so that the parameter stays physical; uniform = relative half-width); names: m, b, k, T, "
               "k_am, psi1, psi3, psi5, sigma0, sigma1, beta0, beta1, beta2")


def montecarlo_cmd(
    controller: Path = typer.Option(..., "--controller", help="CONTROLLER.json written by 'piezostage design'"),
    reference: str = typer.Option(..., "--reference", help="reference: " + REFERENCES_HELP),
    out: Path = typer.Option(..., "--out", help="study folder: spec.json, chunks/, draws.csv, summary.json, monte-carlo.png"),
    spread: str = typer.Option("m=0.1,k=0.1,T=0.05,beta0=0.2,sigma1=0.2,psi3=0.2", "--spread", help=SPREAD_HELP),
    draws: int = typer.Option(100, "--draws", help="number of true plants"),
    seed: int = SEED_OPTION,
    duration: float = DURATION_OPTION,
    window: float = WINDOW_OPTION,
    axis: Axis = typer.Option(Axis.x, "--axis", help="twin axis whose nominal parameters are the centre"),
    ideal: bool = typer.Option(False, "--ideal", help="bare model of Eq. (1)-(6): no noise, quantisation, lags, 2nd mode or delay"),
    substeps: int = SUBSTEPS_OPTION,
    scheduler: str = SCHEDULER_OPTION,
    workers: int = WORKERS_OPTION,
    chunk_draws: int = CHUNK_DRAWS_OPTION,
    resume: bool = RESUME_OPTION,
    overwrite: bool = OVERWRITE_OPTION,
    tolerance: float = typer.Option(10.0, "--tolerance", help="accuracy a plant must reach: e_max within this many "
                                    "per mille of the reference range (the summary gives the probability of missing "
                                    "it, next to that of a failed run)"),
    no_figure: bool = typer.Option(False, "--no-figure", help="skip monte-carlo.png"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
):
    """Monte Carlo robustness of a controller on N true plants; writes draws.csv, summary.json, monte-carlo.png.

    draws.csv: one row per plant (parameters in SI, e_rms/e_max in per mille and nm, status).
    """
    from ..controllers.serialization import load_controller
    from ..errors import ParameterError
    from ..models.twin import digital_twin
    from ..scale import Uncertainty, monte_carlo
    from ..scale._figure import monte_carlo_figure, most_influential
    from ..scale._study import study_lock

    ctrl = load_controller(controller)
    ref = parse_reference(reference)
    duration = _positive("duration", duration, 1e-4, 3600.0)
    if not 1 <= draws <= 10_000_000:
        raise fail(f"--draws must be an integer within [1, 10000000], got {draws}")
    check_backend(scheduler, workers)
    if not (tolerance > 0 and tolerance < float("inf")):
        raise fail(f"--tolerance must be a positive number of per mille, got {tolerance:g}")
    try:
        unc = Uncertainty.parse(spread)
    except ParameterError as exc:
        raise fail(f"--spread {spread!r}: {exc}") from None
    stage = digital_twin(ideal=ideal)
    n_total = draws
    folder = Path(out)
    with study_lock(folder):  # the figure too: another run on --out refuses until this one is done
        with progress(f"{draws} draws of {ctrl.kind} tracking {reference}", n_total, enabled=not quiet) as adv:
            res = monte_carlo(ctrl, unc, reference=ref, duration=duration, draws=draws, seed=seed, plant=stage,
                              axis=axis.value, substeps=substeps, window=window, chunk_draws=chunk_draws,
                              backend=scheduler, workers=workers, out=out, resume=resume, overwrite=overwrite,
                              progress=done_callback(adv), tolerance=tolerance)
        if not no_figure:
            monte_carlo_figure(res, folder / "monte-carlo.png", kind=ctrl.kind,
                              title=f"{ctrl.kind} on {draws} plants around the twin's {axis.value} axis ({spread})")
    s = res.summary()
    typer.echo(f"{s['n_ok']} of {s['n_draws']} draws ran to the end: failed-run probability "
               f"{_probability(s['failure_probability'])}" + "".join(f"; {k}: draws {v[:10]}" for k, v in s["failed_draws"].items()))
    t = s["tolerance"]
    typer.echo(f"{t['n_exceeding']} of {s['n_draws']} draws miss the tolerance e_max <= {t['permille']:g} per mille "
               f"(a failed run counts as a miss): probability {_probability(t['exceedance_probability'])}"
               + (f"; draws {t['exceeding_draws'][:10]}" if t["exceeding_draws"] else ""))
    typer.echo(f"supervisor tripped in {s['n_tripped']} of {s['n_draws']} draws"
               + (f" (draws {s['tripped_draws'][:10]})" if s["n_tripped"] else ""))
    rows = [("e_rms [per mille]", "e_rms_permille"), ("e_max [per mille]", "e_max_permille"), ("e_rms [nm]", "e_rms_nm"),
            ("e_max [nm]", "e_max_nm"), ("saturated share", "sat_frac")]
    typer.echo(f"{'metric':<20}{'mean':>11}{'q50':>11}{'q95':>11}{'max':>11}  worst draw")
    for label, key in rows:
        m = s["metrics"][key]
        if m is None:
            continue
        typer.echo(f"{label:<20}{m['mean']:>11.4g}{m['q50']:>11.4g}{m['q95']:>11.4g}{m['max']:>11.4g}  {m['worst_draw']}")
    f, rho = most_influential(res)
    if f is not None:
        typer.echo(f"most influential parameter on e_max: {f} (Spearman rho = {rho:.2f})")
    typer.echo(f"wrote {folder / 'draws.csv'}, {folder / 'summary.json'}" + ("" if no_figure else f", {folder / 'monte-carlo.png'}"))


def _probability(p: dict) -> str:
    return f"{p['estimate']:.3g} (95 % CI {p['ci95'][0]:.3g} to {p['ci95'][1]:.3g})"


def register(app: typer.Typer) -> None:
    app.command("monte-carlo")(montecarlo_cmd)
    old_command(app, "montecarlo", "monte-carlo", montecarlo_cmd)
