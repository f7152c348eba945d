"""``piezostage export-fmu``: a designed controller (CONTROLLER.json), or the plant (``twin`` or an identified
MODEL.json), as an FMI 2.0 co-simulation FMU."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from .common import Axis, fail

__all__ = ["register"]


def _kind_of(source: str) -> str:
    """"controller" for a CONTROLLER.json written by 'piezostage design', "plant" for twin or a MODEL.json"""
    if source == "twin":
        return "plant"
    path = Path(source)
    if not path.is_file():
        raise fail(f"SOURCE {source!r} does not exist (give a CONTROLLER.json written by 'piezostage design', 'twin' "
                   "or a MODEL.json written by 'piezostage identify')")
    try:
        fmt = json.loads(path.read_text()).get("format")
    except (ValueError, AttributeError, UnicodeDecodeError):
        raise fail(f"SOURCE {source!r} is not a JSON file written by piezostage") from None
    if fmt == "piezostage-controller":
        return "controller"
    if fmt == "piezostage-identified-model":
        return "plant"
    raise fail(f"SOURCE {source!r}: expected a CONTROLLER.json (format 'piezostage-controller') or a MODEL.json (format "
               f"'piezostage-identified-model'), got format {fmt!r}")


def export_fmu_cmd(
    source: str = typer.Argument(..., metavar="SOURCE", help="CONTROLLER.json written by 'piezostage design' (controller "
                                 "FMU), or 'twin' / a MODEL.json written by 'piezostage identify' (plant FMU)"),
    out: Path = typer.Option(..., "--out", help="the .fmu file to write (atomically)"),
    name: str = typer.Option(None, "--name", help="model identifier (a C identifier; default piezo_KIND / piezo_stage)"),
    fs: float = typer.Option(20_000.0, "--fs", help="plant: sampling rate = 1 / communication step [Hz]"),
    substeps: int = typer.Option(None, "--substeps", help="plant: RK4 steps per period (default: simulate's)"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="plant: stage axis"),
    seed: int = typer.Option(0, "--seed", help="plant: default of the noise-seed parameter"),
    ideal: bool = typer.Option(False, "--ideal", help="plant: no realism items (no noise, delay, quantisation, lags, "
                                                      "second mode)"),
):
    """Export a designed controller, or the plant, as an FMI 2.0 co-simulation FMU (binary for this machine + sources)."""
    from ..deploy.fmu import export_controller_fmu, export_plant_fmu

    if out.suffix != ".fmu":
        raise fail(f"--out must name a .fmu file, got {str(out)!r}")
    if _kind_of(source) == "controller":
        from ..controllers.serialization import load_controller

        # the controller of the file: its gains, supervisor and repetitive stage (what Controller.step() runs)
        ex = export_controller_fmu(load_controller(Path(source)), out, identifier=name)
    else:
        ex = export_plant_fmu(source, out, fs=fs, substeps=substeps, axis=axis.value, seed=seed, ideal=ideal,
                              identifier=name or "piezo_stage")
    ins = [v.name for v in ex.variables if v.causality == "input"]
    outs = [v.name for v in ex.variables if v.causality == "output"]
    n_par = sum(v.causality in ("parameter", "calculatedParameter") for v in ex.variables)
    typer.echo(f"wrote {ex.path}  (FMI 2.0 co-simulation, {ex.platform} binary + sources, GUID {ex.guid})")
    typer.echo(f"{ex.kind} '{ex.model_identifier}': fixed step {1e6 / ex.fs:.6g} us (fs = {ex.fs:g} Hz)\n"
               f"  inputs:  {', '.join(ins)}\n  outputs: {', '.join(outs)}\n  parameters: {n_par} (see "
               f"modelDescription.xml)\ncheck it:  python -c \"import fmpy; print(fmpy.validation.validate_fmu("
               f"'{ex.path}'))\"")


def register(app: typer.Typer) -> None:
    app.command("export-fmu")(export_fmu_cmd)
