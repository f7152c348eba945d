"""``piezostage learn``: a learned feedforward for a periodic reference, trial by trial on the twin
(or on the bare model of an identified MODEL.json), under a designed controller."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import Axis, fail, hold_out

__all__ = ["register"]


def _plant(target: str, ideal: bool):
    from ..models.params import StageParams
    from ..models.twin import Realism, Stage, digital_twin

    if target == "twin":
        return digital_twin(ideal=ideal)
    p = Path(target)
    if p.suffix.lower() != ".json":
        raise fail(f"the learning target must be 'twin' or an identified MODEL.json, got {target!r}")
    from ..identification import load_model

    params: StageParams = load_model(p).params
    return Stage(x=params, y=params, z=params, realism=Realism.ideal(), name=p.stem)


def learning_figure(table, path: Path, *, title: str) -> Path:
    """error per trial (log scale), true and measured, per mille; written atomically as PNG"""
    from ..reports.learning_figures import learning_figure as draw

    trials = [row["trial"] for row in table]
    return draw([(label, trials, [row.get(key) for row in table], style, None)
                 for key, label, style in (("e_rms_permille", "true displacement", "o-"),
                                           ("e_measured_rms_permille", "reading", "s--"),
                                           ("image_e_rms_permille", "true, image region", "^-"))],
                path, title=title)


def learn_cmd(
    target: str = typer.Argument("twin", help="'twin' (the digital twin) or MODEL.json (its bare identified model)"),
    controller: Path = typer.Option(..., "--controller", help="CONTROLLER.json written by 'piezostage design' (an "
                                    "AISMC: design it with --purpose learning)"),
    reference: str = typer.Option(..., "--reference", help="periodic reference: multi, sine:F, triangle:F or "
                                  "raster:RATE[,range=UM,lines=N,...] (its fast axis)"),
    trials: int = typer.Option(10, "--trials", help="learning trials (trial 0 is the loop without learning)"),
    out: Path = typer.Option(..., "--out", help="output folder (files replaced atomically)"),
    method: str = typer.Option("inverse", "--method", help="inverse (the linearised closed loop's inverse) or "
                               "phase-lead (model free)"),
    gain: float = typer.Option(1.0, "--gain", help="learning gain (0, 2]"),
    gain_min: float = typer.Option(0.1, "--gain-min", help="decreasing gain: trial j learns with max(gain-min, "
                                   "gain/(j+1)); 0 = constant gain"),
    q_cutoff: float = typer.Option(600.0, "--q-cutoff", help="zero-phase Q-filter corner [Hz]"),
    lead: float = typer.Option(2.0, "--lead", help="phase-lead: lead [samples]"),
    adds_to: str = typer.Option("reference", "--adds-to", help="what the feedforward is added to: reference [m] "
                                "or u, the controller's output [V] (suits a linear loop such as the PID)"),
    model_update: str = typer.Option("fixed", "--model-update", help="inverse: fixed (the linearised loop) or "
                                     "secant (refined at each harmonic from the trials; needs --periods >= 3)"),
    sensor_bandwidth: float = typer.Option(None, "--sensor-bandwidth", help="known sensor corner [Hz] that the "
                                           "learning compensates (default: the twin's; 0 = not given)"),
    periods: int = typer.Option(3, "--periods", help="periods per trial (the first is not learned from)"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="stage axis"),
    ideal: bool = typer.Option(False, "--ideal", help="twin: the bare model (no noise, lags, ...)"),
    seed: int = typer.Option(0, "--seed", help="sensor-noise seed of trial 0 (trial j: seed + j)"),
    quiet: bool = typer.Option(False, "--quiet", help="no per-trial lines"),
):
    """Learn a feedforward for a periodic reference: writes feedforward.npz (one period added to the
    reference, or to the controller's output with --adds-to u, for 'simulate --feedforward'),
    trials.csv, metrics.json and learning.png."""
    from .. import io as pio
    from ..controllers.serialization import load_controller
    from ..errors import ParameterError
    from ..learning import ILC, ILCOptions, TwinTrials, closed_loop_response, learn, reference_period
    from ..signals.raster import raster_from_spec
    from .simulate import parse_reference

    ctrl = load_controller(controller)
    if getattr(getattr(ctrl, "gains", None), "purpose", None) == "tracking" and not quiet:
        typer.echo("note: this AISMC was designed for tracking; under a learned feedforward 'piezostage design ... "
                   "--purpose learning' passes less sensor noise to the true displacement")
    ref = parse_reference(reference)
    raster = raster_from_spec(reference) if reference.strip().lower().startswith("raster") else None
    plant = _plant(target, ideal)
    if sensor_bandwidth is None:
        sensor_bandwidth = plant.realism.sensor_bandwidth
    try:
        opts = ILCOptions(method=method, gain=gain, gain_min=(gain_min or None) if gain_min < gain else None,
                          q_cutoff=q_cutoff, lead=lead, sensor_bandwidth=sensor_bandwidth, periods=periods,
                          settle=1 if periods > 1 else 0, adds_to=adds_to, model_update=model_update)
        fs = 1.0 / ctrl.dt
        one = reference_period(ref, fs)
        response = None
        if opts.method == "inverse":   # linearised about the reference's mean position
            response = closed_loop_response(ctrl, plant, axis=axis.value, y0=float(one.mean()), adds_to=opts.adds_to)
        rho = ILC(one, fs, opts, response).rho
    except ParameterError as exc:
        raise fail(f"--reference {reference!r}: {exc}" if "period" in str(exc) else str(exc)) from None
    folder = hold_out(out)

    def show(row):
        if not quiet:
            img = f", image region {row['image_e_rms_permille']:.3g}" if "image_e_rms_permille" in row else ""
            typer.echo(f"trial {row['trial']:3d}: e_rms {row['e_rms_permille']:.4g} per mille true ({row['e_rms_nm']:.4g} nm)"
                       f"{img}, {row['e_measured_rms_permille']:.4g} measured")

    metrics = None
    if raster is not None:
        def metrics(t, r, x):
            return raster.metrics(t, x, r=r)
    if rho is not None and not quiet:
        typer.echo(f"convergence from the model: rho = max |Q (1 - gain L T)| = {rho:.3g} "
                   f"({'monotonic' if rho < 1 else 'NOT monotonic'} for the linearised loop)")
    res = learn(TwinTrials(plant, ctrl, axis=axis.value, seed=seed), ref, trials=trials, options=opts,
                response=response, metrics=metrics, callback=show, name=reference)
    res.feedforward.save(folder / "feedforward.npz")
    keys = list(res.table[0])
    pio.write_csv(folder / "trials.csv", {k: [row.get(k, float("nan")) for row in res.table] for k in keys})
    first, last = res.table[0], res.table[-1]
    pio.write_json(folder / "metrics.json", {
        "reference": reference, "controller": ctrl.kind, "target": target, "axis": axis.value, "fs": 1.0 / ctrl.dt,
        "options": opts.to_dict(), "rho": res.rho, "trials": res.table,
        "improvement_true": first["e_rms_permille"] / last["e_rms_permille"],
        "feedforward": {"file": "feedforward.npz", "adds_to": res.feedforward.adds_to, "samples": res.feedforward.n,
                        "period_s": res.feedforward.period}})
    learning_figure(res.table, folder / "learning.png", title=f"{ctrl.kind} + learning on {reference} ({target})")
    if not quiet:
        typer.echo(f"wrote {folder / 'feedforward.npz'}, trials.csv, metrics.json, learning.png; true error "
                   f"{first['e_rms_permille']:.4g} -> {last['e_rms_permille']:.4g} per mille "
                   f"({first['e_rms_permille'] / last['e_rms_permille']:.3g}x)")


def register(app: typer.Typer) -> None:
    app.command("learn")(learn_cmd)
