"""``piezostage simulate``: open-loop runs of the paper's excitations, or closed-loop runs of a designed
controller (``--controller CONTROLLER.json --reference ...``), on the digital twin."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path

import typer

from .common import Axis, choice, fail, hold_out, progress

__all__ = ["register"]


#: the open-loop excitations (``signals.EXCITATIONS``), and their old spellings (deprecated aliases)
EXCITATION_NAMES = ("paper-sine", "paper-multi")
OLD_EXCITATIONS = {"seed-sine": "paper-sine", "seed-multi": "paper-multi"}


class Format(str, Enum):
    csv = "csv"
    npz = "npz"


def _positive(name: str, value: float, low: float | None = None, high: float | None = None) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise fail(f"--{name} must be a positive finite number, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise fail(f"--{name} must be within [{low:g}, {high:g}], got {value:g}")
    return float(value)


REFERENCES_HELP = ("sine:F (10 + 10(1 - cos 2 pi F t) um), multi (the multi-frequency reference), step:UM (constant "
                   "UM um from t = 0, the stage starting at rest at 0), transient (20 + 10 sin(2 pi 10 t) um), "
                   "triangle:F (10-30 um at F Hz), raster:RATE[,range=UM,lines=N,...] (the fast axis of a raster "
                   "scan)")


def parse_reference(text: str):
    """a reference Signal [m] from the CLI spelling (see ``REFERENCES_HELP``)"""
    from ..errors import ParameterError
    from ..signals import Step, Triangle, multi_reference, sine_reference, transient_reference

    name, _, arg = text.strip().partition(":")
    name = name.lower()

    def number(what):
        try:
            v = float(arg)
        except ValueError:
            raise fail(f"--reference {text!r}: {what} must be a number, e.g. {name}:10") from None
        if not math.isfinite(v) or v <= 0:
            raise fail(f"--reference {text!r}: {what} must be a positive finite number")
        return v

    try:
        if name == "sine":
            return sine_reference(number("the frequency [Hz]"))
        if name == "multi" and not arg:
            return multi_reference()
        if name == "transient" and not arg:
            return transient_reference()
        if name == "step":
            um = number("the step height [um]")
            return Step(final=um * 1e-6, initial=um * 1e-6, unit="m")
        if name == "raster":
            from ..signals.raster import raster_from_spec

            return raster_from_spec(text).fast
        if name == "triangle":
            return Triangle(low=10e-6, high=30e-6, frequency=number("the frequency [Hz]"), unit="m")
    except ParameterError as exc:
        raise fail(f"--reference {text!r}: {exc}") from None
    raise fail(f"unknown --reference {text!r}; use one of: {REFERENCES_HELP}")


CONTACT_HELP = ("an elastic object touched above a position: 'k=0.3,at=22[,c=50]' (k_c relative to the axis's "
                "stiffness k, surface at AT um, optional damping c in N*s/m)")


def parse_contact(text: str) -> dict:
    """the Realism contact items from the CLI spelling (see ``CONTACT_HELP``)"""
    names = {"k": "contact_stiffness", "at": "contact_position", "c": "contact_damping"}
    out = {}
    for part in text.split(","):
        key, eq, val = part.strip().partition("=")
        if not eq or key not in names:
            raise fail(f"--contact {text!r}: expected key=value pairs of k, at and c ({CONTACT_HELP})")
        try:
            v = float(val)
        except ValueError:
            raise fail(f"--contact {text!r}: {key} must be a number, got {val!r}") from None
        if not math.isfinite(v) or (key != "at" and v < 0) or (key == "k" and v == 0):
            raise fail(f"--contact {text!r}: {key} must be a finite number" + (" > 0" if key == "k" else
                                                                               "" if key == "at" else " >= 0"))
        out[names[key]] = v * 1e-6 if key == "at" else v
    if "contact_stiffness" not in out or "contact_position" not in out:
        raise fail(f"--contact {text!r} needs both k and at ({CONTACT_HELP})")
    return out


def tracking_metrics(res, t_start: float) -> dict:
    """e_rms / e_max over t >= t_start, in per mille of the reference range (of the step height for a
    constant reference) and in nm, on the true displacement x and on the measured y"""
    import numpy as np

    from ..simulation.metrics import error_stats

    w = res.window(t_start)
    r = res.r[w, 0]
    rng = float(np.ptp(r))
    if not rng > 0:   # a constant reference (step from rest): relative to the step height
        rng = float(np.max(np.abs(r)))
    out = {"window_s": float(res.t[-1] - res.t[w][0] + 1.0 / res.fs), "range_um": rng * 1e6}
    for name, sig in (("x", res.x[w, 0]), ("y", res.y[w, 0])):
        out[name] = error_stats(sig - r, rng)
    return out


def simulate_cmd(
    out: Path = typer.Option(..., "--out", help="output folder (created if needed; files are replaced atomically)"),
    excitation: str = typer.Option(None, "--excitation", metavar="[paper-sine|paper-multi]",
                                   help="open loop: the paper's DAC excitation [V], paper-sine (5 Hz, 0-2 V) or "
                                   "paper-multi (16 + 20 Hz, 0-5.8 V)"),
    controller: Path = typer.Option(None, "--controller", help="closed loop: CONTROLLER.json written by 'piezostage design'"),
    reference: str = typer.Option(None, "--reference", help="closed-loop reference: " + REFERENCES_HELP),
    window: float = typer.Option(None, "--window", help="closed loop: evaluate the error over the last WINDOW "
                                 "seconds (default: the last half of the run)"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="stage axis to drive"),
    ideal: bool = typer.Option(False, "--ideal", help="bare model of Eq. (1)-(6): no noise, quantisation, lags, 2nd mode, coupling, delay or mismatch"),
    duration: float = typer.Option(1.0, "--duration", help="simulated time in s"),
    fs: float = typer.Option(None, "--fs", help="control/sampling rate [Hz], 1e3 to 1e5 (default 20000, or the "
                             "controller's rate)"),
    substeps: int = typer.Option(10, "--substeps", help="RK4 steps per sample period"),
    fmt: Format = typer.Option(Format.csv, "--format", help="simulation.csv or simulation.npz"),
    no_figure: bool = typer.Option(False, "--no-figure", help="skip hysteresis.png"),
    seed: int = typer.Option(0, "--seed", help="sensor-noise seed"),
    payload: float = typer.Option(0.0, "--payload", help="a payload mounted on the platform: added moving mass [kg]"),
    contact: str = typer.Option(None, "--contact", help=CONTACT_HELP),
    feedforward: Path = typer.Option(None, "--feedforward", help="closed loop: FF.npz written by 'piezostage learn', "
                                     "added to the reference periodically from t = 0"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
):
    """Simulate the digital twin and write simulation.csv, params.json and hysteresis.png.

    Open loop (--excitation): columns t_s,u_V,x_um,y_um. Closed loop (--controller with --reference):
    columns t_s,r_um,u_V,x_um,y_um, and the tracking error is printed.
    """
    import numpy as np

    from .. import io as pio
    from ..models.twin import digital_twin
    from ..signals import EXCITATIONS
    from ..simulation import simulate

    closed = controller is not None
    if excitation is not None:
        excitation = choice("--excitation", excitation, EXCITATION_NAMES, OLD_EXCITATIONS)
    if excitation is None and not closed:
        raise fail("give --excitation paper-sine or --excitation paper-multi (open loop), or --controller CONTROLLER.json "
                   "with --reference (closed loop)")
    if excitation is not None and closed:
        raise fail("give either --excitation (open loop) or --controller (closed loop), not both")
    if closed and reference is None:
        raise fail("--controller needs --reference: " + REFERENCES_HELP)
    if reference is not None and not closed:
        raise fail("--reference needs --controller CONTROLLER.json (closed loop)")
    if feedforward is not None and not closed:
        raise fail("--feedforward needs --controller CONTROLLER.json (closed loop)")
    if window is not None and not closed:
        raise fail("--window applies to closed-loop runs (--controller) only")
    duration = _positive("duration", duration, 1e-6, 3600.0)
    ctrl = None
    if closed:
        from ..controllers.serialization import load_controller

        ctrl = load_controller(controller)
        ref = parse_reference(reference)
        if fs is None:
            fs = ctrl.gains.fs
        elif abs(fs - ctrl.gains.fs) > 1e-9 * fs:
            raise fail(f"{controller} was designed for {ctrl.gains.fs:g} Hz but --fs is {fs:g} Hz; design it again "
                       f"with 'piezostage design ... --fs {fs:g}' or drop --fs")
    elif fs is None:
        fs = 20000.0
    fs = _positive("fs", fs, 1e3, 1e5)
    if window is not None:
        window = _positive("window", window, 1.0 / fs, duration)
    if not 1 <= substeps <= 1000:
        raise fail(f"--substeps must be an integer within [1, 1000], got {substeps}")
    n = int(round(duration * fs))
    if n < 2:
        raise fail(f"--duration {duration:g} s at --fs {fs:g} Hz gives {n} sample(s); need at least 2")
    if not (math.isfinite(payload) and payload >= 0):
        raise fail(f"--payload must be a mass >= 0 [kg], got {payload!r}")
    items = {"payload_mass": float(payload), **(parse_contact(contact) if contact is not None else {})}
    folder = hold_out(out)
    stage = digital_twin(ideal=ideal, **items)
    what = f"{ctrl.kind} tracking {reference}" if closed else excitation
    with progress(f"simulating {what} on axis {axis.value}", 1.0, enabled=not quiet and n >= 200_000) as adv:
        last = [0.0]

        def cb(frac):
            adv(frac - last[0])
            last[0] = frac

        run = dict(axis=axis.value, duration=duration, fs=fs, substeps=substeps, seed=seed,
                   progress=cb if (not quiet and n >= 200_000) else None)
        if closed:
            ff = None
            if feedforward is not None:
                from ..learning import load_feedforward

                ff = load_feedforward(feedforward)
            res = simulate(stage, controller=ctrl, reference=ref, feedforward=ff, **run)
        else:
            res = simulate(stage, excitation=EXCITATIONS[excitation](), **run)
    cols = {"t_s": res.t}
    if closed:
        cols["r_um"] = res.r[:, 0] * 1e6
    cols.update({"u_V": res.u[:, 0], "x_um": res.x[:, 0] * 1e6, "y_um": res.y[:, 0] * 1e6})
    if fmt is Format.csv:
        pio.write_csv(folder / "simulation.csv", cols)
    else:
        pio.write_npz(folder / "simulation.npz", cols)
    true = stage.true_params(axis.value)
    pio.write_json(folder / "params.json", true.replace(m=true.m + payload).to_dict())  # the simulated plant
    if not no_figure:
        from ..reports.figures import hysteresis_figure

        hysteresis_figure(res.u[:, 0], res.x[:, 0], folder / "hysteresis.png",
                          title=f"{what} on axis {axis.value} ({'ideal model' if ideal else 'digital twin'})",
                          y_measured=res.y[:, 0])
    if not quiet:
        typer.echo(f"wrote {folder / ('simulation.' + fmt.value)} ({n} samples), {folder / 'params.json'}"
                   + ("" if no_figure else f", {folder / 'hysteresis.png'}"))
    if closed:
        t0 = res.t[-1] + 1.0 / fs - (window if window is not None else 0.5 * duration)
        mt = tracking_metrics(res, t0)
        x, y = mt["x"], mt["y"]
        tp = stage.true_params(axis.value)
        sat = float(np.mean((res.u[:, 0] <= tp.u_min) | (res.u[:, 0] >= tp.u_max)))
        typer.echo(f"tracking error over the last {mt['window_s']:.4g} s (reference range {mt['range_um']:.4g} um): "
                   f"e_rms = {x['e_rms_permille']:.3g} per mille ({x['e_rms_nm']:.4g} nm), "
                   f"e_max = {x['e_max_permille']:.3g} per mille ({x['e_max_nm']:.4g} nm) on the true displacement; "
                   f"on the measured y: e_rms = {y['e_rms_permille']:.3g} per mille ({y['e_rms_nm']:.4g} nm), "
                   f"e_max = {y['e_max_permille']:.3g} per mille ({y['e_max_nm']:.4g} nm); "
                   f"output at a voltage limit on {100 * sat:.3g} % of the samples")


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_cmd)
