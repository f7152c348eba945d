"""``piezostage analyze``: a controller's loop on a model or on the twin, from the linearisation and
measured on a simulation by a small multisine."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from .common import Axis, fail, hold_out, progress

__all__ = ["register", "margin_rows"]

_ROWS = (("gain margin [dB]", "gain_margin_db", "{:.3f}"), ("  at [Hz]", "phase_crossover_hz", "{:.5g}"),
         ("phase margin [deg]", "phase_margin_deg", "{:.2f}"), ("  at [Hz]", "gain_crossover_hz", "{:.5g}"),
         ("modulus margin [-]", "modulus_margin", "{:.3f}"), ("peak sensitivity Ms", "peak_sensitivity", "{:.3f}"),
         ("  at [Hz]", "peak_sensitivity_hz", "{:.5g}"), ("bandwidth |T| -3 dB [Hz]", "bandwidth_hz", "{:.5g}"),
         ("bandwidth |S| -3 dB [Hz]", "sensitivity_bandwidth_hz", "{:.5g}"))


def _cell(v, fmt: str) -> str:
    if isinstance(v, (int, float)) and math.isfinite(v):
        return fmt.format(v)
    return "inf" if v == math.inf else "-"


def margin_rows(columns: dict) -> list[str]:
    """text table of margins: ``columns`` maps a column title to a Margins.as_dict()"""
    names = list(columns)
    lines = [f"{'':26s}" + "".join(f"{n:>16s}" for n in names)]
    for label, key, fmt in _ROWS:
        cells = [_cell(columns[n].get(key, math.nan), fmt) for n in names]
        lines.append(f"{label:26s}" + "".join(f"{c:>16s}" for c in cells))
    return lines


def _measure_plant(model, source: str, fs: float, axis: str):
    """the Stage a measurement runs on: the twin itself, or the design's simulation of a model"""
    from ..models.twin import Stage

    if isinstance(model, Stage):
        return model, "the digital twin"
    from ..controllers.design import design_model

    return design_model(model, fs, axis).stage, f"a simulation of {source} (its parameters, dead time as delay + lag)"


def analyze_cmd(
    controller: Path = typer.Argument(..., metavar="C.json", help="controller file (piezostage design)"),
    model: str = typer.Argument(..., metavar="MODEL.json|twin", help="identified model, or 'twin' (the digital twin)"),
    out: Path = typer.Option(None, "--out", help="folder for analysis.json, loop.csv, measured_loop.csv and the figures"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="axis of the twin"),
    y0: float = typer.Option(20.0, "--y0", help="operating position [um]"),
    measure: bool = typer.Option(True, "--measure/--no-measure", help="also measure the loop by multisine injection on a simulation"),
    amplitude: float = typer.Option(5.0, "--amplitude", help="RMS of the injected multisine at the plant input [mV]"),
    periods: int = typer.Option(5, "--periods", help="multisine periods averaged (after one transient period)"),
    period: float = typer.Option(0.4, "--period", help="multisine period [s] (line spacing 1/period)"),
    nominal: bool = typer.Option(False, "--nominal", help="twin: linearise the nominal model instead of the simulated plant"),
    seed: int = typer.Option(0, "--seed", help="sensor-noise seed of the measurement"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
):
    """Loop gain L = K P (broken at the plant input), S, T, gain/phase/modulus margins and bandwidth:
    from the linearised plant and controller kernel, and measured on a simulation of the plant by a
    small multisine injected at the plant input (the way a real loop is measured)."""
    import numpy as np

    from .. import io as pio
    from ..analysis import loop_analysis
    from ..deploy.measure import measure_loop
    from ..controllers.serialization import load_controller
    from ..models.twin import Stage
    from .design import load_design_model

    for name, v in (("y0", y0), ("amplitude", amplitude), ("period", period)):
        if not (math.isfinite(v) and v > 0):
            raise fail(f"--{name} must be a positive number, got {v!r}")
    if periods < 2:
        raise fail(f"--periods must be >= 2, got {periods}")
    ctrl = load_controller(controller)
    plant = load_design_model(model)
    is_twin = isinstance(plant, Stage)
    if nominal and not is_twin:
        raise fail("--nominal applies to the twin only (an identified model is already a nominal model)")
    ax = axis.value
    la = loop_analysis(ctrl, plant, axis=ax, y0=y0 * 1e-6, true=is_twin and not nominal)
    what = ("the twin's simulated plant (nominal + mismatch)" if is_twin and not nominal
            else "the twin's nominal model" if is_twin else model)
    typer.echo(f"{ctrl.kind} at {1 / ctrl.dt:g} Hz on {what}, operating point y0 = {y0:g} um "
               f"(u0 = {la.controller.operating_point['u0_V']:.4g} V)")
    typer.echo(f"  controller linearisation: {la.controller.note}; {la.controller.n_states} states")
    typer.echo(f"  closed loop of the linearisation: {'stable' if la.stable else 'UNSTABLE'} "
               f"(largest pole |z| = {la.max_pole:.6f})")
    cols = {"linearised": la.margins.as_dict()}
    me = None
    if measure:
        mplant, mwhat = _measure_plant(plant, model, 1.0 / ctrl.dt, ax)
        with progress(f"measuring on {mwhat}", 1.0, enabled=not quiet) as adv:
            me = measure_loop(ctrl, mplant, y0=y0 * 1e-6, amplitude=amplitude * 1e-3, period=period,
                              n_periods=periods, seed=seed, axis=ax)
            adv(1.0)
        cols["measured"] = me.margins.as_dict()
        typer.echo(f"  measured on {mwhat}: {amplitude:g} mV RMS multisine at the plant input, {me.f.size} lines "
                   f"{me.f.min():.4g}-{me.f.max():.4g} Hz, {periods} periods of {me.period:g} s; median line SNR "
                   f"{np.median(me.snr):.3g}")
    for line in margin_rows(cols):
        typer.echo(line)
    if out is not None:
        folder = hold_out(out)

        def db(x):
            return 20 * np.log10(np.abs(x))

        pio.write_csv(folder / "loop.csv", {"f_Hz": la.f, "L_mag_dB": db(la.L), "L_phase_deg": np.degrees(np.unwrap(np.angle(la.L))),
                                            "S_mag_dB": db(la.S), "T_mag_dB": db(la.T)}, fmt="%.10g")
        doc = {"controller": str(controller), "kind": ctrl.kind, "fs_hz": 1 / ctrl.dt, "plant": what, "axis": ax,
               "y0_um": y0, "linearised": la.summary()}
        if me is not None:
            pio.write_csv(folder / "measured_loop.csv", {"f_Hz": me.f, "L_mag_dB": db(me.L),
                                                         "L_phase_deg": np.degrees(np.unwrap(np.angle(me.L))),
                                                         "S_mag_dB": db(me.S), "T_mag_dB": db(me.T), "snr": me.snr},
                          fmt="%.10g")
            doc["measured"] = me.summary()
        pio.write_json(folder / "analysis.json", doc)
        try:
            from ..reports.frequency_figures import loop_figures

            figs = loop_figures(la, folder, measurement=me)
            typer.echo(f"wrote {folder / 'analysis.json'}, {folder / 'loop.csv'}"
                       + (f", {folder / 'measured_loop.csv'}" if me is not None else "")
                       + f", {figs['bode']} and {figs['nyquist']}")
        except Exception as exc:  # noqa: BLE001 - the numbers are written
            typer.echo(f"wrote {folder / 'analysis.json'}; figures not written: {exc}", err=True)


def register(app: typer.Typer) -> None:
    app.command("analyze")(analyze_cmd)
