"""``piezostage simulate``: open-loop runs of the seed's excitations on the digital twin."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path

import typer

from .common import fail, progress

__all__ = ["register"]


class Excitation(str, Enum):
    seed_sine = "seed-sine"
    seed_multi = "seed-multi"


class Axis(str, Enum):
    x = "x"
    y = "y"
    z = "z"


class Format(str, Enum):
    csv = "csv"
    npz = "npz"


def _positive(name: str, value: float, low: float | None = None, high: float | None = None) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise fail(f"--{name} must be a positive finite number, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise fail(f"--{name} must be within [{low:g}, {high:g}], got {value:g}")
    return float(value)


def simulate_cmd(
    out: Path = typer.Option(..., "--out", help="output folder (created if needed; files are replaced atomically)"),
    excitation: Excitation = typer.Option(None, "--excitation", help="open-loop DAC excitation of the seed"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="stage axis to drive"),
    ideal: bool = typer.Option(False, "--ideal", help="bare model of Eq. (1)-(6): no noise, quantisation, lags, 2nd mode, coupling, delay or mismatch"),
    duration: float = typer.Option(1.0, "--duration", help="simulated time [s]"),
    fs: float = typer.Option(20000.0, "--fs", help="control/sampling rate [Hz], 1e3 to 1e5"),
    substeps: int = typer.Option(10, "--substeps", help="RK4 steps per sample period"),
    fmt: Format = typer.Option(Format.csv, "--format", help="simulation.csv or simulation.npz"),
    no_figure: bool = typer.Option(False, "--no-figure", help="skip hysteresis.png"),
    seed: int = typer.Option(0, "--seed", help="sensor-noise seed"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
):
    """Simulate the digital twin and write simulation.csv (t_s,u_V,x_um,y_um), params.json and hysteresis.png."""
    from .. import io as pio
    from ..models.twin import digital_twin
    from ..signals import EXCITATIONS
    from ..simulation import simulate

    if excitation is None:
        raise fail("give --excitation seed-sine or --excitation seed-multi")
    duration = _positive("duration", duration, 1e-6, 3600.0)
    fs = _positive("fs", fs, 1e3, 1e5)
    if not 1 <= substeps <= 1000:
        raise fail(f"--substeps must be an integer within [1, 1000], got {substeps}")
    n = int(round(duration * fs))
    if n < 2:
        raise fail(f"--duration {duration:g} s at --fs {fs:g} Hz gives {n} sample(s); need at least 2")
    folder = pio.ensure_dir(out)
    stage = digital_twin(ideal=ideal)
    sig = EXCITATIONS[excitation.value]()
    with progress(f"simulating {excitation.value} on axis {axis.value}", 1.0, enabled=not quiet and n >= 200_000) as adv:
        last = [0.0]

        def cb(frac):
            adv(frac - last[0])
            last[0] = frac

        res = simulate(stage, excitation=sig, axis=axis.value, duration=duration, fs=fs, substeps=substeps,
                       seed=seed, progress=cb if (not quiet and n >= 200_000) else None)
    cols = {"t_s": res.t, "u_V": res.u[:, 0], "x_um": res.x[:, 0] * 1e6, "y_um": res.y[:, 0] * 1e6}
    if fmt is Format.csv:
        pio.write_csv(folder / "simulation.csv", cols)
    else:
        pio.write_npz(folder / "simulation.npz", cols)
    pio.write_json(folder / "params.json", stage.true_params(axis.value).to_dict())
    if not no_figure:
        from ..reports.figures import hysteresis_figure

        hysteresis_figure(res.u[:, 0], res.x[:, 0], folder / "hysteresis.png",
                          title=f"{excitation.value} on axis {axis.value} ({'ideal model' if ideal else 'digital twin'})",
                          y_measured=res.y[:, 0])
    if not quiet:
        typer.echo(f"wrote {folder / ('simulation.' + fmt.value)} ({n} samples), {folder / 'params.json'}"
               + ("" if no_figure else f", {folder / 'hysteresis.png'}"))


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_cmd)
