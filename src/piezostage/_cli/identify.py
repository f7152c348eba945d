"""``piezostage identify`` and ``piezostage predict``: fit a model to a record, simulate a model."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import deprecated, fail, progress, renamed
from .simulate import OLD_EXCITATIONS

__all__ = ["register"]

_FAMILIES = ("hfm", "bouc-wen", "prandtl-ishlinskii", "linear")
_DYN = ("auto", "full", "quasi-static")
_OUT_UNITS = ("m", "mm", "um", "nm")


def _check_out(out: Path, suffix: str) -> Path:
    if out.exists() and out.is_dir():
        raise fail(f"--out {str(out)!r} is a folder; give a file name ending in {suffix}")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise fail(f"--out: folder {str(folder)!r} does not exist")
    return out


def _fmt(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.4g}" for x in v[:6]) + (", ..." if len(v) > 6 else "") + "]"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _figure(model, rec, y_fit, path: Path, scale: float, unit: str) -> None:
    import numpy as np

    from ..reports.figures import _plt, save_figure

    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    t = rec.t
    n = rec.n
    # a window of about five input periods (or the whole record)
    per = model.provenance.get("period_samples") or max(1, n // 5)
    lo = max(0, n - 5 * int(per))
    a1.plot(t[lo:], rec.y[lo:] / scale, color="#7f7f7f", lw=1.0, label="measured")
    a1.plot(t[lo:], y_fit[lo:] / scale, color="#d62728", lw=1.0, ls="--", label=f"{model.family} (simulation)")
    a1.set_xlabel("time [s]")
    a1.set_ylabel(f"output [{unit}]")
    a1.legend(frameon=False)
    a1.grid(True, alpha=0.3)
    a2.plot(rec.u[lo:], rec.y[lo:] / scale, color="#7f7f7f", lw=0.8, label="measured")
    a2.plot(rec.u[lo:], y_fit[lo:] / scale, color="#d62728", lw=0.8, ls="--", label=model.family)
    a2.set_xlabel(f"input [{rec.input_unit}]")
    a2.set_ylabel(f"output [{unit}]")
    a2.set_title("hysteresis loop")
    a2.grid(True, alpha=0.3)
    m = model.metrics["estimation"]
    fig.suptitle(f"{model.family} ({model.dynamics}): RMSE {m['rmse'] / scale:.4g} {unit}, fit {m['fit_percent']:.2f} %")
    del np
    save_figure(fig, path)


def identify_cmd(
    record: Path = typer.Argument(None, help="record file: CSV (header line), NPZ, MAT or PI data-recorder text"),
    family: str = typer.Option(None, "--family", help="model family: hfm, bouc-wen, prandtl-ishlinskii, linear, or "
                              "auto (every family, with and without creep, chosen by its error on held-out data or "
                              "on the --validate record)"),
    input: str = typer.Option(None, "--input", help="input column (voltage or force)"),
    output: str = typer.Option(None, "--output", help="measured output column (displacement)"),
    out: Path = typer.Option(..., "--out", help="MODEL.json to write (the figure goes to MODEL.png)"),
    fs: float = typer.Option(None, "--fs", help="sampling rate [Hz] (must agree with a time column if both exist)"),
    time: str = typer.Option(None, "--time", help="time column [s] (default: t, t_s, time or time_s)"),
    input_unit: str = typer.Option("V", "--input-unit", help="V (voltage-driven stage) or N (force)"),
    output_unit: str = typer.Option("m", "--output-unit", help="unit of the output column: m, mm, um or nm"),
    dynamics: str = typer.Option("auto", "--dynamics", help="auto, full or quasi-static"),
    validate: Path = typer.Option(None, "--validate", help="second record (same columns) to validate on"),
    seed: int = typer.Option(0, "--seed", help="seed of the global optimisation stage"),
    creep: str = typer.Option("0", "--creep", help="creep: 0 (none), N first-order lags (1-8) or log (a "
                              "logarithmic creep, one gain); not with --family auto, which tries them"),
    creep_drive: str = typer.Option("displacement", "--creep-drive", help="what drives the creep: displacement "
                                    "(the hysteresis output) or input"),
    input_hysteresis: str = typer.Option("none", "--input-hysteresis", help="hfm: hysteresis on the input side "
                                         "before the dynamics: none (Eq. (6) alone) or play (--n-play play operators "
                                         "on the voltage, which the designed controllers invert)"),
    n_play: int = typer.Option(6, "--n-play", help="--input-hysteresis play: at most this many play operators "
                                "(1-8; radii and weights fitted)"),
    rate_dependent: bool = typer.Option(False, "--rate-dependent", help="prandtl-ishlinskii: play radii that grow "
                                        "with the input's rate, r_i (1 + c |du/dt|) (needs a record at more than one "
                                        "rate; --family auto tries it on such a record)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    device: str = typer.Option(None, "--device", help="record on a PI controller instead of a file: pi://HOST[:PORT] "
                               "(wave generator + data recorder, open loop; needs PIPython); the record is saved "
                               "as MODEL.record.txt"),
    axis: str = typer.Option("1", "--axis", help="--device: the controller's axis"),
    excitation: str = typer.Option("paper-multi", "--excitation", help="--device: paper-multi, paper-sine or "
                                   "multisine[:f_min=1,f_max=1000,rms=0.6,offset=3,period=1,seed=0], each with "
                                   "an optional scale=K [V/V]"),
    duration: float = typer.Option(None, "--duration", help="--device: excitation length [s] (default: 0.5 "
                                   "paper-multi, 0.4 paper-sine, one period multisine)"),
    timeout: float = typer.Option(10.0, "--timeout", help="--device: the longest wait for an answer of the "
                                  "controller [s] (beyond the excitation's own length)"),
    old_model: str = typer.Option(None, "--model", hidden=True),  # the old name of --family (--model is a file elsewhere)
):
    """Identify a model from a voltage (or force) / displacement record and save MODEL.json + MODEL.png."""
    model = renamed("--model", "--family", old_model, family)
    if model is None:
        raise fail(f"missing option --family: the model family, one of {', '.join(_FAMILIES)} or auto")
    if model not in _FAMILIES + ("auto",):
        raise fail(f"--family must be one of {', '.join(_FAMILIES)} or auto; got {model!r}")
    name, sep, rest = excitation.partition(":")
    if name in OLD_EXCITATIONS:  # --device's excitation under its old name (seed-multi, seed-sine)
        deprecated(f"--excitation {name}", f"--excitation {OLD_EXCITATIONS[name]}")
        excitation = OLD_EXCITATIONS[name] + sep + rest
    if creep != "log" and not (creep.isdigit() and 0 <= int(creep) <= 8):
        raise fail(f"--creep must be 0 to 8 or log, got {creep!r}")
    creep_opt = creep if creep == "log" else int(creep)
    if model == "auto" and creep_opt:
        raise fail("--creep is chosen by --family auto itself; give it with a model family")
    if creep_drive not in ("displacement", "input"):
        raise fail(f"--creep-drive must be displacement or input, got {creep_drive!r}")
    if input_hysteresis not in ("none", "play"):
        raise fail(f"--input-hysteresis must be none or play, got {input_hysteresis!r}")
    if not 1 <= n_play <= 8:
        raise fail(f"--n-play must be 1 to 8, got {n_play}")
    plays = {}
    if input_hysteresis == "play":
        if model != "hfm":
            raise fail(f"--input-hysteresis play needs --family hfm, got --family {model}")
        if dynamics == "quasi-static":
            raise fail("--input-hysteresis play needs full dynamics: use --dynamics full or auto")
        plays = {"input_hysteresis": "play", "n_play": n_play}
    if rate_dependent:
        if model != "prandtl-ishlinskii":
            raise fail(f"--rate-dependent needs --family prandtl-ishlinskii, got --family {model}")
    extra = {"rate_dependent": True} if rate_dependent else {}
    if dynamics not in _DYN:
        raise fail(f"--dynamics must be one of {', '.join(_DYN)}, got {dynamics!r}")
    if input_unit not in ("V", "N"):
        raise fail(f"--input-unit must be V or N, got {input_unit!r}")
    if output_unit not in _OUT_UNITS:
        raise fail(f"--output-unit must be one of {', '.join(_OUT_UNITS)}, got {output_unit!r}")
    if fs is not None and not (fs > 0 and fs < float("inf")):
        raise fail(f"--fs must be a positive number of Hz, got {fs!r}")
    if seed < 0:
        raise fail(f"--seed must be >= 0, got {seed}")
    if model == "prandtl-ishlinskii" and dynamics == "full":
        raise fail("prandtl-ishlinskii is rate-independent: use --dynamics quasi-static or auto")
    out = _check_out(out, ".json")
    if device is not None:  # the record comes from a PI controller (deploy.pi), not from a file
        if record is not None or input is not None or output is not None or validate is not None:
            raise fail("--device records its own input and output: give no RECORD, --input, --output or --validate")
        from ..deploy.pi import identification_record

        rec = identification_record(device, axis=axis, excitation=excitation, duration=duration,
                                    save=out.with_suffix(".record.txt"), timeout=timeout)
        typer.echo(f"recorded {rec.n} samples at {rec.fs:g} Hz on {device} axis {axis} ({excitation}); "
                   f"saved {out.with_suffix('.record.txt')}")
    elif record is None or input is None or output is None:
        raise fail("give a RECORD file with --input and --output, or --device pi://HOST:PORT")
    else:
        for f in (record, validate):  # the commonest mistake, told before the identification is loaded
            if f is not None and not f.exists():
                raise fail(f"record file {str(f)!r} does not exist")
    # after the cheap checks: these load the kernels
    from ..identification import estimator, evaluate_model, load_record
    from ..identification.data import OUTPUT_UNITS

    if device is None:
        rec = load_record(record, input=input, output=output, time=time, fs=fs, input_unit=input_unit,
                          output_unit=output_unit)
    val = None
    if validate is not None:
        val = load_record(validate, input=input, output=output, time=time, fs=fs, input_unit=input_unit,
                          output_unit=output_unit)
    scale = OUTPUT_UNITS[output_unit]
    with progress(f"identifying {model} on {rec.n} samples", 1.0, enabled=not quiet) as adv:
        last = [0.0]

        def cb(frac, msg):
            if frac > last[0]:
                adv(frac - last[0])
                last[0] = frac

        common = dict(dynamics=dynamics, input_unit=input_unit, output_unit=output_unit, seed=seed)
        if model == "auto":
            from ..identification import select_model

            est = select_model(rec.u, rec.y, dt=rec.dt, validation=None if val is None else (val.u, val.y),
                               progress=cb, **common)
        else:
            if plays and dynamics == "auto":
                common["dynamics"] = "full"
            est = estimator(model, creep=creep_opt, creep_drive=creep_drive, progress=cb, **plays, **extra, **common)
            est.fit(rec.u, rec.y, dt=rec.dt)
        adv(1.0 - last[0])
    mdl = est.model_
    metrics = dict(mdl.metrics)
    prov = dict(mdl.provenance)
    prov["record"] = {"path": str(record) if device is None else f"{device} axis {axis} ({excitation})",
                      "input": rec.input_name, "output": rec.output_name,
                      "time_base": rec.time_source, "output_unit": output_unit}
    if val is not None:
        mv, _ = evaluate_model(mdl, val.u, val.y, dt=val.dt)
        metrics["validation"] = mv
        prov["validation_record"] = str(validate)
    import dataclasses

    mdl = dataclasses.replace(mdl, metrics=metrics, provenance=prov)

    # report
    if "selection" in prov:
        sel = prov["selection"]
        typer.echo(f"model selection: {sel['method']}")
        typer.echo(f"  {'candidate':46s} {'val. RMSE [' + output_unit + ']':>18s} {'val. NRMSE':>11s} {'fit [s]':>8s}")
        for r in sel["candidates"]:
            if "validation_rmse" in r:
                typer.echo(f"{'*' if r['selected'] else ' '} {r['label']:46s} {r['validation_rmse'] / scale:18.6g} "
                           f"{r['validation_nrmse']:11.5f} {r['fit_s']:8.1f}")
            else:
                typer.echo(f"  {r['label']:46s} not fitted: {r['error']}")
        typer.echo(f"selected: {sel['selected']} (refitted on the whole record)")
    typer.echo(f"model: {mdl.family}, dynamics: {mdl.dynamics} ({prov['dynamics_reason']})")
    if mdl.creep_taus:
        typer.echo(f"creep: {len(mdl.creep_taus)} lags driven by the {mdl.creep_drive}, time constants "
                   f"{', '.join(f'{t:.3g}' for t in mdl.creep_taus)} s, gains {', '.join(f'{g:.4g}' for g in mdl.creep_gains)}")
    if mdl.input_play:
        typer.echo(f"input plays: {len(mdl.input_play)} operators (radius {mdl.input_unit}, weight) "
                   + ", ".join(f"({r:.3g}, {w:.3g})" for r, w in mdl.input_play))
    if "resonance" in prov:
        typer.echo(f"resonance: {prov['resonance']['statement']}")
    typer.echo(f"fixed: {prov['fixed']['statement']}")
    if "decimation" in prov:
        typer.echo(prov["decimation"]["statement"])
    typer.echo(f"initial state: {prov['initial_state']}"
               + (f"; {prov['skipped_startup_samples']} start-up samples excluded" if prov['skipped_startup_samples'] else ""))
    typer.echo(f"{'record':12s} {'RMSE [' + output_unit + ']':>16s} {'NRMSE':>10s} {'fit %':>9s} {'samples':>8s}")
    for name, m in metrics.items():
        typer.echo(f"{name:12s} {m['rmse'] / scale:16.6g} {m['nrmse']:10.5f} {m['fit_percent']:9.3f} {m['n']:8d}")
    typer.echo(f"dead time: {mdl.dead_time * 1e6:.4g} us = {mdl.dead_time_samples:.3f} samples "
               f"({prov.get('dead_time_fit', 'whole samples').split(':')[0]}); output offset: "
               f"{mdl.offset / scale:.6g} {output_unit}; noise RMS estimate: {mdl.noise_rms / scale:.4g} {output_unit}")
    lim = "unbounded" if mdl.u_min is None else f"{mdl.u_min:g} to {mdl.u_max:g} {mdl.input_unit}"
    typer.echo(f"input limits: {lim}")
    typer.echo("parameters:")
    for k, v in mdl.parameters().items():
        typer.echo(f"  {k:12s} = {_fmt(v['value']):>14s} {v['unit']}")
    typer.echo("identified invariants:")
    for k, v in mdl.invariants().items():
        typer.echo(f"  {k:16s} = {_fmt(v)}")
    mdl.save(out)
    png = out.with_suffix(".png")
    try:
        _figure(mdl, rec, est.y_fit_, png, scale, output_unit)
        typer.echo(f"wrote {out} and {png}")
    except Exception as exc:  # the model is saved; a figure failure is reported, not fatal  # noqa: BLE001
        typer.echo(f"wrote {out}; figure not written: {exc}", err=True)


def _parse_x0(text: str, names) -> list[float]:
    import math

    try:
        vals = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise fail(f"--x0 must be comma-separated numbers ({', '.join(names) or 'this model has no state'}), got {text!r}") from None
    if len(vals) != len(names):
        raise fail(f"--x0 needs {len(names)} value(s) for this model ({', '.join(names) or 'no state'}), got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise fail(f"--x0 values must be finite, got {text!r}")
    return vals


def predict_cmd(
    model_file: Path = typer.Argument(..., metavar="MODEL.json", help="model written by 'piezostage identify'"),
    record: Path = typer.Argument(..., help="record with the input column"),
    input: str = typer.Option(..., "--input", help="input column"),
    out: Path = typer.Option(..., "--out", help="PREDICTION.csv to write (columns t_s,y_pred_<unit>)"),
    fs: float = typer.Option(None, "--fs", help="sampling rate [Hz] (must agree with a time column if both exist)"),
    time: str = typer.Option(None, "--time", help="time column [s] (default: t, t_s, time or time_s)"),
    x0: str = typer.Option(None, "--x0", help="initial model state, comma-separated SI values (see MODEL.json state_names); default: rest"),
):
    """Simulate a model on a record's input (free run, from rest unless --x0) and write PREDICTION.csv."""
    from .. import io as pio
    from ..identification import load_model, load_record
    from ..identification.data import OUTPUT_UNITS

    if fs is not None and not (fs > 0 and fs < float("inf")):
        raise fail(f"--fs must be a positive number of Hz, got {fs!r}")
    out = _check_out(out, ".csv")
    mdl = load_model(model_file)
    rec = load_record(record, input=input, output=None, time=time, fs=fs, input_unit=mdl.input_unit)
    state = None if x0 is None else _parse_x0(x0, mdl.state_names)
    y = mdl.simulate(rec.u, dt=rec.dt, x0=state)
    unit = mdl.output_unit
    pio.write_csv(out, {"t_s": rec.t, f"y_pred_{unit}": y / OUTPUT_UNITS[unit]}, fmt="%.12g")
    typer.echo(f"wrote {out} ({rec.n} samples, {mdl.family} {mdl.dynamics} model, output in {unit})")


def register(app: typer.Typer) -> None:
    app.command("identify")(identify_cmd)
    app.command("predict")(predict_cmd)
