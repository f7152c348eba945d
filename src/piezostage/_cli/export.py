"""``piezostage export-c``: a designed controller as C99 code; ``piezostage run-twin``: the real-time
loop (paced or lockstep) of a designed controller against the digital twin."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from .common import Axis, fail, hold_out

__all__ = ["register"]


def _load_gains(controller: Path):
    from ..controllers.serialization import load_gains

    if controller.is_dir():
        raise fail(f"CONTROLLER {str(controller)!r} is a folder: give the CONTROLLER.json written by 'piezostage design'")
    return load_gains(controller)  # DataError -> exit 2 with its message


def export_c_cmd(
    controller: Path = typer.Argument(..., metavar="CONTROLLER.json", help="controller file written by 'piezostage design'"),
    out: Path = typer.Option(..., "--out", help="folder for NAME.h and NAME.c (created if needed; files replaced atomically)"),
    name: str = typer.Option("piezo_ctrl", "--name", help="C prefix of every exported symbol (a C identifier)"),
):
    """Export a designed controller (any registered family: aismc, pid, smc, smc-pi, ...) as self-contained C99 code."""
    from ..deploy.c_export import export_c

    gains = _load_gains(controller)
    ex = export_c(gains, hold_out(out), name)
    N = name.upper()
    typer.echo(f"wrote {ex.header}\nwrote {ex.source}")
    typer.echo(
        f"\n{ex.kind} controller at fs = {ex.fs:g} Hz (call {name}_step every {1e6 / ex.fs:.6g} us).\n"
        f"compile:  cc -O2 -std=c99 -ffp-contract=off -c {ex.source.name}   (link with -lm)\n"
        f"use:\n"
        f"    #include \"{ex.header.name}\"\n"
        f"    static {name}_state st;\n"
        f"    {name}_reset(&st);                                   /* at start-up */\n"
        f"    u = {name}_step(&st, y_m, r_m, r_dot, r_ddot);       /* every period: m, m, m/s, m/s^2 -> V */\n"
        f"  r_dot / r_ddot = NAN when not known (derived from the r_m samples); write u to the DAC.\n"
        f"  monitors: {', '.join(f'{N}_MON_' + m.upper() for m in ex.monitors) or 'none'} via {name}_monitor(&st, id)."
    )


def run_twin_cmd(
    controller: Path = typer.Argument(..., metavar="CONTROLLER.json", help="controller file written by 'piezostage design'"),
    reference: str = typer.Option("sine:10", "--reference", help="reference: sine:F, multi, step:UM, transient, triangle:F"),
    duration: float = typer.Option(1.0, "--duration", help="run length [s]"),
    out: Path = typer.Option(None, "--out", help="recording to write (.npz, atomic; checkpoint segments for long runs)"),
    lockstep: bool = typer.Option(False, "--lockstep", help="no wall-clock pacing: reproduces 'piezostage simulate'"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="axis of the twin"),
    seed: int = typer.Option(0, "--seed", help="sensor-noise seed"),
    y_max: float = typer.Option(None, "--y-max", help="safety stop when y exceeds this [um]"),
    max_lateness: float = typer.Option(None, "--max-lateness", help="safety stop when a period starts this late [ms]"),
):
    """Run a designed controller in the real-time loop against the digital twin (one period per write)."""
    from ..controllers.serialization import controller_from_gains
    from ..deploy import RealTimeLoop, SafetyLimits, SafetyStopError, TwinInterface
    from .simulate import parse_reference

    if not (math.isfinite(duration) and 0 < duration <= 3600):
        raise fail(f"--duration must be within (0, 3600] s, got {duration!r}")
    if seed < 0:
        raise fail(f"--seed must be >= 0, got {seed}")
    for opt, v in (("--y-max", y_max), ("--max-lateness", max_lateness)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise fail(f"{opt} must be a positive number, got {v!r}")
    if out is not None and out.suffix != ".npz":
        raise fail(f"--out must name a .npz file, got {str(out)!r}")
    gains = _load_gains(controller)
    ref = parse_reference(reference)
    ctrl = controller_from_gains(gains)
    twin = TwinInterface(fs=gains.fs, axis=axis.value, seed=seed)
    limits = SafetyLimits(y_max=None if y_max is None else y_max * 1e-6,
                          max_lateness=None if max_lateness is None else max_lateness * 1e-3)
    loop = RealTimeLoop(ctrl, twin, ref, gains.fs, duration, limits=limits, realtime=not lockstep, recording=out)
    try:
        res = loop.run()
    except SafetyStopError as exc:
        raise fail(str(exc)) from None
    st = res.pacing()
    e = res.y[:, 0] - res.r[:, 0]
    tail = e[res.n_steps // 2:]
    typer.echo(f"{'lockstep' if lockstep else 'paced'} run: {res.n_steps} periods at {res.fs:g} Hz, "
               f"RMS error (second half) {1e9 * float(math.sqrt((tail ** 2).mean())):.4g} nm")
    typer.echo(f"compute time p50 / p99 / max: {st['compute_p50_us']:.3g} / {st['compute_p99_us']:.3g} / "
               f"{st['compute_max_us']:.3g} us")
    if not lockstep:
        typer.echo(f"lateness p50 / p99 / max: {st['lateness_p50_us']:.3g} / {st['lateness_p99_us']:.3g} / "
                   f"{st['lateness_max_us']:.3g} us; overruns {res.overruns} ({100 * st['overrun_fraction']:.3g} %)")
    if out is not None:
        typer.echo(f"wrote {out}")


def register(app: typer.Typer) -> None:
    app.command("export-c")(export_c_cmd)
    app.command("run-twin")(run_twin_cmd)
