"""``piezostage frf``: the frequency response of a record, its resonances, and a model's on top."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from .common import fail, hold_out

__all__ = ["register"]

_UNITS = ("m", "mm", "um", "nm")


def _output_unit(column: str, given: str | None) -> tuple[str, str]:
    """(unit, how it was chosen): --output-unit, else the column name's suffix (y_um -> um), else m"""
    if given is not None:
        if given not in _UNITS:
            raise fail(f"--output-unit must be one of {', '.join(_UNITS)}, got {given!r}")
        return given, "--output-unit"
    low = column.lower()
    for u in ("um", "nm", "mm", "m"):
        if low.endswith("_" + u):
            return u, f"from the column name {column!r} (--output-unit to override)"
    return "m", "default (--output-unit to change)"


def _model_response(model_arg: str, rec, y_mean: float):
    """(label, LinearPlant) of --model: a MODEL.json, or 'twin' (the digital twin's simulated plant)"""
    from ..analysis import linearize

    if model_arg == "twin":
        from ..models import digital_twin

        if rec.input_unit != "V":
            raise fail(f"--model twin is voltage-driven; the record's input is in {rec.input_unit}")

        return "digital twin (simulated plant, linearised)", linearize(digital_twin(), true=True, x0=y_mean,
                                                                       fs=rec.fs, delay_samples=0)
    from ..identification import load_model

    mdl = load_model(Path(model_arg))
    if mdl.input_unit != rec.input_unit:
        raise fail(f"--model {model_arg!r} was identified with input unit {mdl.input_unit}, the record's input is "
                   f"{rec.input_unit}")
    return (f"{mdl.family} model (linearised)",
            linearize(mdl, x0=y_mean - float(mdl.offset), fs=rec.fs, delay_samples=0))


def frf_cmd(
    record: Path = typer.Argument(..., help="record file: CSV (header line), NPZ, MAT or PI data-recorder text"),
    input: str = typer.Option(..., "--input", help="input column (e.g. u_V)"),
    output: str = typer.Option(..., "--output", help="output column (e.g. y_um)"),
    out: Path = typer.Option(..., "--out", help="folder for frf.csv, bode.png and resonances.json"),
    method: str = typer.Option("h1", "--method", help="h1 (per-period exact for a periodic input, else Welch) or lpm"),
    model: str = typer.Option(None, "--model", help="MODEL.json (piezostage identify) or 'twin': its linearised FRF overlaid"),
    period: int = typer.Option(None, "--period", help="samples per input period (default: detected)"),
    skip: float = typer.Option(0.0, "--skip", help="seconds at the start of the record to leave out"),
    nperseg: int = typer.Option(None, "--nperseg", help="Welch segment length [samples]"),
    fs: float = typer.Option(None, "--fs", help="sampling rate [Hz] (must agree with a time column if both exist)"),
    time: str = typer.Option(None, "--time", help="time column [s] (default: t, t_s, time or time_s)"),
    input_unit: str = typer.Option("V", "--input-unit", help="V or N"),
    output_unit: str = typer.Option(None, "--output-unit", help="m, mm, um or nm (default: from the column name, else m)"),
    f_max: float = typer.Option(None, "--f-max", help="highest frequency searched for resonances [Hz]"),
):
    """Estimate the frequency response output/input of a record, find its resonances (frequency and
    damping from a second-order fit around each peak) and write frf.csv and bode.png."""
    import numpy as np

    from .. import io as pio
    from ..analysis import estimate_frf, find_resonances
    from ..identification import load_record
    from ..identification.data import OUTPUT_UNITS

    if method not in ("h1", "lpm"):
        raise fail(f"--method must be h1 or lpm, got {method!r}")
    if input_unit not in ("V", "N"):
        raise fail(f"--input-unit must be V or N, got {input_unit!r}")
    if fs is not None and not (math.isfinite(fs) and fs > 0):
        raise fail(f"--fs must be a positive number of Hz, got {fs!r}")
    if not (math.isfinite(skip) and skip >= 0):
        raise fail(f"--skip must be a number of seconds >= 0, got {skip!r}")
    if period is not None and period < 2:
        raise fail(f"--period must be a number of samples >= 2, got {period}")
    if f_max is not None and not (math.isfinite(f_max) and f_max > 0):
        raise fail(f"--f-max must be a positive number of Hz, got {f_max!r}")
    unit, unit_how = _output_unit(output, output_unit)
    if out.exists() and not out.is_dir():
        raise fail(f"--out {str(out)!r} exists and is not a folder")
    rec = load_record(record, input=input, output=output, time=time, fs=fs, input_unit=input_unit, output_unit=unit)
    n_skip = int(round(skip * rec.fs))
    frf = estimate_frf(rec.u, rec.y, fs=rec.fs, method=method, period=period, nperseg=nperseg, skip=n_skip,
                       input_unit=rec.input_unit, output_unit=unit)
    scale = 1.0 / OUTPUT_UNITS[unit]
    frf_u = frf.scaled(scale, output_unit=unit)                 # output/input in the record's units
    res = find_resonances(frf, f_max=f_max)
    y_mean = float(np.mean(rec.y[n_skip:]))

    mdl_resp = None
    mdl_modes = []
    label = ""
    if model is not None:
        label, lp = _model_response(model, rec, y_mean)
        fm = np.geomspace(max(frf.f.min(), 1e-3), min(frf.f.max(), 0.4999 * rec.fs), 2000)
        fm = np.unique(np.concatenate([fm, frf.f]))
        mdl_resp = (fm, lp.discrete_response(fm, rec.fs) * scale)
        mdl_modes = lp.modes()

    folder = hold_out(out)
    frf_u.to_csv(folder / "frf.csv")
    summary = {
        "record": str(record), "input": rec.input_name, "output": rec.output_name,
        "unit": f"{unit}/{rec.input_unit}", "output_unit_source": unit_how, "fs_hz": rec.fs,
        "method": frf.method, "n_averages": frf.n_averages, "resolution_hz": frf.resolution, "notes": list(frf.notes),
        "lines": int(frf.f.size), "coherent_fraction": float(np.mean(frf.coherence > 0.95)),
        "resonances": [r.as_dict() for r in res],
        "model": None if model is None else {"source": model, "label": label, "modes": mdl_modes},
    }
    pio.write_json(folder / "resonances.json", summary)

    typer.echo(f"FRF of {rec.output_name} / {rec.input_name} [{unit}/{rec.input_unit}] ({unit_how}), {frf.method}: "
               f"{frf.f.size} lines, {frf.resolution:.4g} Hz resolution, {frf.n_averages} averages")
    for note in frf.notes:
        typer.echo(f"  {note}")
    typer.echo(f"  coherence > 0.95 on {100 * summary['coherent_fraction']:.1f} % of the lines")
    if res:
        typer.echo(f"{'resonance':>10s} {'f [Hz]':>10s} {'zeta':>9s} {'peak [dB]':>10s} {'fit err':>8s}"
                   + (f" {'model f [Hz]':>13s} {'model zeta':>11s}" if mdl_modes else ""))
        for i, r in enumerate(res, 1):
            line = (f"{i:10d} {r.f_hz:10.5g} {r.zeta:9.4g} {r.peak_db + 20 * math.log10(scale):10.4g} "
                    f"{r.fit_error:8.3g}")
            if mdl_modes:
                m = min(mdl_modes, key=lambda m: abs(math.log(m["f_hz"] / r.f_hz)))
                if abs(math.log(m["f_hz"] / r.f_hz)) < 0.1:
                    line += f" {m['f_hz']:13.5g} {m['zeta']:11.4g}"
            typer.echo(line)
    else:
        typer.echo("no resonance found (no coherent peak standing 6 dB above its surroundings)")
    png = folder / "bode.png"
    try:
        from ..reports.frequency_figures import bode_figure

        bode_figure(frf_u.f, frf_u.H, png, coherence=frf_u.coherence, model=mdl_resp, resonances=res,
                    unit=f"{unit}/{rec.input_unit}", title=f"{Path(record).name}: {rec.output_name} / {rec.input_name}",
                    labels=("measured", label or "model"))
        typer.echo(f"wrote {folder / 'frf.csv'}, {folder / 'resonances.json'} and {png}")
    except Exception as exc:  # the numbers are written; a figure failure is reported, not fatal  # noqa: BLE001
        typer.echo(f"wrote {folder / 'frf.csv'} and {folder / 'resonances.json'}; figure not written: {exc}", err=True)


def register(app: typer.Typer) -> None:
    app.command("frf")(frf_cmd)
