"""``piezostage export-fmu``: a designed controller (CONTROLLER.json) as an FMI 2.0 co-simulation FMU."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from .common import fail

__all__ = ["register"]


def _kind_of(source: str) -> str:
    """"controller" for a CONTROLLER.json written by 'piezostage design'"""
    path = Path(source)
    if not path.is_file():
        raise fail(f"SOURCE {source!r} does not exist (give a CONTROLLER.json written by 'piezostage design')")
    try:
        fmt = json.loads(path.read_text()).get("format")
    except (ValueError, AttributeError, UnicodeDecodeError):
        raise fail(f"SOURCE {source!r} is not a JSON file written by piezostage") from None
    if fmt == "piezostage-controller":
        return "controller"
    raise fail(f"SOURCE {source!r}: expected a CONTROLLER.json (format 'piezostage-controller'), got format {fmt!r}")


def export_fmu_cmd(
    source: str = typer.Argument(..., metavar="SOURCE", help="CONTROLLER.json written by 'piezostage design'"),
    out: Path = typer.Option(..., "--out", help="the .fmu file to write (atomically)"),
    name: str = typer.Option(None, "--name", help="model identifier (a C identifier; default piezo_KIND)"),
):
    """Export a designed controller as an FMI 2.0 co-simulation FMU (binary for this machine + sources)."""
    from ..deploy.fmu import export_controller_fmu

    if out.suffix != ".fmu":
        raise fail(f"--out must name a .fmu file, got {str(out)!r}")
    _kind_of(source)
    from ..controllers.serialization import load_gains

    gains = load_gains(Path(source))
    ex = export_controller_fmu(gains, out, identifier=name)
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
