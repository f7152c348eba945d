"""``piezostage design``: a controller file from an identified model or from the digital twin."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path

import typer

from .common import Axis, fail, late_help, renamed

__all__ = ["register", "load_design_model", "summary_rows", "controller_family", "controller_help"]


class Mode(str, Enum):
    lqr = "lqr"
    fixed_time = "fixed-time"


class Purpose(str, Enum):
    tracking = "tracking"
    learning = "learning"


def load_design_model(source: str):
    """``twin`` -> the digital twin (a Stage); otherwise the identified model in the JSON file
    ``source`` (refused when quasi-static or not a hysteresis-friction model)."""
    from ..errors import DataError

    if source == "twin":
        from ..models.twin import digital_twin

        return digital_twin()
    path = Path(source)
    if not path.exists():
        raise fail(f"MODEL {source!r} does not exist: give a MODEL.json written by 'piezostage identify', or 'twin'")
    if path.is_dir():
        raise fail(f"MODEL {source!r} is a folder: give the MODEL.json file written by 'piezostage identify', or 'twin'")
    try:
        from ..identification import load_model
    except ImportError as exc:  # pragma: no cover - identification not installed
        raise fail(f"cannot read identified models in this installation ({exc}); use 'twin'") from exc
    try:
        model = load_model(path)
    except DataError:
        raise
    except (ValueError, KeyError, TypeError, OSError) as exc:
        raise fail(f"MODEL {source!r} is not a readable identified model: {exc}") from exc
    dyn = getattr(model, "dynamics", "full")
    if dyn == "quasi-static":
        raise fail(f"MODEL {source!r} is a quasi-static model (dynamics 'quasi-static': no mass and damping were "
                   "identified), so there are no dynamics to design a feedback loop against; identify again with "
                   "full dynamics ('piezostage identify ... --dynamics full')")
    family = getattr(model, "family", "hfm")
    if family not in ("hfm", "linear"):
        raise fail(f"MODEL {source!r} is a {family!r} model; controller design needs a stage model: the "
                   "hysteresis-friction model of the paper (family 'hfm') or a linear one")
    return model


def summary_rows(gains, model=None) -> list[tuple[str, str, str]]:
    """(name, value, unit) rows describing a design: the family's summary (``ControllerFamily.summary``),
    or every scalar gain field with its unit for a family without one"""
    from ..controllers.families import fmt
    from ..controllers.registry import family_of
    from ..controllers.serialization import field_units

    rows = [("sampling rate fs", f"{gains.fs:.6g}", "Hz")]
    fam = family_of(gains)
    if fam is not None and fam.summary is not None:
        return rows + list(fam.summary(gains, model))
    units = field_units(type(gains))
    for name, v in (fam.gains_to_dict(gains) if fam is not None else {}).items():
        if name != "fs" and isinstance(v, (bool, int, float, str)):
            rows.append((name, fmt(v), "" if isinstance(v, (bool, str)) else units.get(name, "-")))
    return rows


def _parse_span(text: str | None):
    if text is None:
        return (10e-6, 40e-6)
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise fail(f"--span must be LO:HI in um (e.g. 10:40), got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise fail(f"--span must be LO:HI in um with HI > LO, got {text!r}")
    return (lo * 1e-6, hi * 1e-6)


#: design options of the command: option name -> (generic design keyword, conversion of the given value)
_OPTIONS = {
    "--mode": ("mode", lambda v: v.value),
    "--bandwidth": ("bandwidth", float),
    "--observer-pole-hz": ("p_o", lambda v: 2 * math.pi * v),
    "--layer-gain": ("a", float),
    "--sign": ("sign", bool),
    "--span": ("span", _parse_span),
    "--as-written": ("variant", lambda v: "as-written"),
    "--purpose": ("purpose", lambda v: v.value),
}


def controller_help(what: str = "controller family to design") -> str:
    """help text of a --family option naming a controller family (the registered names)"""
    from ..controllers import registry

    return f"{what}: {', '.join(registry.names())}"


def controller_family(name: str | None, old_name: str | None = None):
    """the registered family named by --family (or by its deprecated old name --controller, ``old_name``),
    with its design by simulation where tuning provides one (``tuning.family``); exit 2 naming the known
    ones otherwise"""
    from ..controllers import registry
    from ..tuning import family

    name = renamed("--controller", "--family", old_name, name)
    if name is None:
        raise fail(f"missing option --family: the controller family, one of {', '.join(registry.names())}")
    if name not in registry.names():
        raise fail(f"--family must be one of {', '.join(registry.names())}; got {name!r}")
    return family(name)


#: the hidden old name of --family (a kind, not a file: --controller names a CONTROLLER.json everywhere else)
OLD_CONTROLLER_OPTION = typer.Option(None, "--controller", hidden=True)


def design_cmd(
    model: str = typer.Argument(..., metavar="MODEL.json|twin",
                                help="identified model written by 'piezostage identify', or 'twin' for the digital twin"),
    family: str = typer.Option(None, "--family", help="controller family to design"),
    out: Path = typer.Option(..., "--out", help="controller file to write (JSON, replaced atomically)"),
    fs: float = typer.Option(20000.0, "--fs", help="sampling rate [Hz], 1e3 to 1e5"),
    mode: Mode = typer.Option(None, "--mode", help="AISMC nominal law (default lqr)"),
    bandwidth: float = typer.Option(None, "--bandwidth", help="nominal closed-loop natural frequency f_n [Hz] "
                                    "(aismc, smc, smc-pi: surface bandwidth) or target crossover (pid)"),
    observer_pole: float = typer.Option(None, "--observer-pole-hz", help="force the HGO pole p_o/(2 pi) [Hz] (aismc; "
                                        "the controller file stores p_o in rad/s)"),
    layer_gain: float = typer.Option(None, "--layer-gain", help="force the boundary-layer gain a [1/s] (aismc)"),
    sign: bool = typer.Option(False, "--sign", help="smc: pure sign law (variant B2-sign)"),
    span: str = typer.Option(None, "--span", help="smc-pi: operating displacement interval LO:HI in um (default 10:40)"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="axis of the twin to design for"),
    seed: int = typer.Option(0, "--seed", help="design-time noise seed"),
    as_written: bool = typer.Option(False, "--as-written", help="aismc: METHOD §3.8 as written (rule bandwidth, "
                                    "no lag terms tau_p = tau_v = 0, no stiffness estimate) instead of the robust design"),
    purpose: Purpose = typer.Option(None, "--purpose", help="aismc: tracking (default: the feedback tracks the "
                                    "reference) or learning (for 'piezostage learn': a learned feedforward tracks, the "
                                    "loop is shaped to pass less sensor noise to the true displacement)"),
    robust: str = typer.Option(None, "--robust", help="aismc: choose the stiffness-estimate settings by simulating "
                               "candidates on this uncertainty set (monte-carlo's --spread text, e.g. 'm=0.3,k=0.3:uniform', or "
                               "'default') and report it; without it the design is measured on the default set "
                               "m,k,beta0,sigma1,psi3 +-30 %, T +-10 % (uniform)"),
    repetitive_period: float = typer.Option(None, "--repetitive-period", metavar="S",
                                            help="add the repetitive stage for references of this period [s] "
                                            "(a whole number of samples; see piezostage.controllers.repetitive)"),
    repetitive_gain: float = typer.Option(None, "--repetitive-gain", help="repetitive learning gain in (0, 1] "
                                          "(default 0.5)"),
    repetitive_lead: str = typer.Option(None, "--repetitive-lead", metavar="N|auto",
                                        help="repetitive phase lead [samples] (default 12); 'auto': the lead of "
                                        "smallest convergence figure rho on the linearised loop"),
    repetitive_cutoff: float = typer.Option(None, "--repetitive-cutoff", help="repetitive Q-filter cutoff [Hz] "
                                            "(default 500)"),
    repetitive_sensor: float = typer.Option(None, "--repetitive-sensor-bandwidth", metavar="HZ",
                                            help="known sensor bandwidth [Hz]: the repetitive stage makes the true "
                                            "displacement follow the reference (the twin's sensor: 10000)"),
    old_controller: str = OLD_CONTROLLER_OPTION,
    old_observer_pole: float = typer.Option(None, "--observer-pole", hidden=True),
):
    """Design a controller and write CONTROLLER.json (load it with piezostage.load_controller)."""
    from rich.console import Console
    from rich.table import Table

    from ..controllers.serialization import save_controller
    from ..tuning import families

    fam = controller_family(family, old_controller)
    observer_pole = renamed("--observer-pole", "--observer-pole-hz", old_observer_pole, observer_pole)
    if not (math.isfinite(fs) and 1e3 <= fs <= 1e5):
        raise fail(f"--fs must be a sampling rate within [1000, 100000] Hz, got {fs!r}")
    if bandwidth is not None and not (math.isfinite(bandwidth) and bandwidth > 0):
        raise fail(f"--bandwidth must be a positive frequency in Hz, got {bandwidth!r}")
    kind = fam.name
    given = {"--mode": mode, "--bandwidth": bandwidth, "--observer-pole-hz": observer_pole, "--layer-gain": layer_gain,
             "--sign": sign or None, "--span": span, "--as-written": as_written or None, "--purpose": purpose}
    options = {}
    for opt, value in given.items():
        if value is None:
            continue
        key, convert = _OPTIONS[opt]
        if not fam.accepts(key):
            takers = [f.name for f in families() if f.design is not None and f.accepts(key)]
            raise fail(f"{opt} applies to --family {', '.join(takers) or '(none)'} only (got --family {kind})")
        options[key] = convert(value)
    for name, v in (("--observer-pole-hz", observer_pole), ("--layer-gain", layer_gain)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise fail(f"{name} must be a positive number, got {v!r}")
    if seed < 0:
        raise fail(f"--seed must be >= 0, got {seed}")
    rc = _repetitive_option(repetitive_period, fs, gain=repetitive_gain, lead=repetitive_lead,
                            cutoff=repetitive_cutoff, sensor_bandwidth=repetitive_sensor)
    m = load_design_model(model)
    ax = axis.value
    for key, value in (("axis", ax), ("seed", seed)):
        if fam.accepts(key):
            options[key] = value
    if robust is not None and kind != "aismc":
        raise fail(f"--robust applies to --family aismc only (got --family {kind})")
    report = None
    if kind == "aismc":
        from ..errors import ParameterError
        from ..tuning import DEFAULT_UNCERTAINTY, robust_aismc, robustness_report

        try:
            if robust is not None:
                text = DEFAULT_UNCERTAINTY if robust.strip().lower() == "default" else robust
                gains, report = robust_aismc(m, uncertainty=text, fs=fs, **options)
            else:
                gains = fam.design_gains(m, fs=fs, **options)
                report = robustness_report(gains, m, axis=ax, seed=seed)
        except ParameterError as exc:
            raise fail(f"--robust: {exc}" if robust is not None else str(exc)) from None
    else:
        gains = fam.design_gains(m, fs=fs, **options)
    source = "digital twin (nominal model + realism)" if model == "twin" else str(model)
    rows = summary_rows(gains, m) + ([] if report is None else report.rows())
    if rc is not None and repetitive_lead is not None and repetitive_lead.strip().lower() == "auto":
        from ..learning.repetitive import design_repetitive

        rc, rho = design_repetitive(fam.make(gains), m, rc.period, axis=ax, gain=rc.gain, cutoff=rc.cutoff,
                                    sensor_bandwidth=rc.sensor_bandwidth)
        rows.append(("repetitive convergence rho (lead auto)", f"{rho:.3g}" + ("" if rho < 1 else " (>= 1: diverges)"),
                     "-"))
    meta = {"model": source, "axis": ax, "command": {"family": kind, "fs": fs, "mode": None if mode is None else mode.value,
                                                     "bandwidth": bandwidth, "observer_pole_hz": observer_pole,
                                                     "layer_gain": layer_gain, "sign": sign, "span_um": span, "seed": seed,
                                                     "robust": robust, "as_written": as_written,
                                                     "purpose": None if purpose is None else purpose.value,
                                                     "repetitive": None if rc is None else rc.to_dict()},
            "summary": [{"name": n, "value": v, "unit": u} for n, v, u in rows]}
    if rc is not None:
        ctrl = fam.make(gains)
        ctrl.repetitive = rc
        rows.append(("repetitive stage", f"period {rc.period:g} s, gain {rc.gain:g}, lead {rc.lead}, Q {rc.cutoff:g} Hz"
                     + ("" if rc.sensor_bandwidth is None else f", sensor {rc.sensor_bandwidth:g} Hz"), ""))
    path = save_controller(gains if rc is None else ctrl, out, meta=meta)
    table = Table(title=f"{kind} design for {source}, axis {ax}")
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for n, v, u in rows:
        table.add_row(n, v, u)
    Console(width=110).print(table)
    typer.echo(f"wrote {path}")


def _repetitive_option(period, fs, **given):
    """the RepetitiveParams of the --repetitive-* options (None without --repetitive-period); exit 2 on a bad one"""
    from ..controllers.repetitive import RepetitiveParams
    from ..errors import ParameterError

    extra = {k: v for k, v in given.items() if v is not None}
    lead = extra.get("lead")
    if isinstance(lead, str):
        if lead.strip().lower() == "auto":
            del extra["lead"]  # chosen after the design; the default stands for the checks here
        else:
            try:
                extra["lead"] = int(lead)
            except ValueError:
                raise fail(f"--repetitive-lead must be a whole number of samples or 'auto', got {lead!r}") from None
    if period is None:
        if extra:
            raise fail(f"--repetitive-{next(iter(extra)).replace('_', '-')} needs --repetitive-period")
        return None
    try:
        rc = RepetitiveParams(period=period, **extra)
        rc.pack(fs)  # a period, cutoff or lead the stage cannot realise at fs
    except ParameterError as exc:
        raise fail(f"--repetitive-period: {exc}") from None
    return rc


def register(app: typer.Typer) -> None:
    app.command("design", cls=late_help(family=controller_help))(design_cmd)
