"""``piezostage design``: a controller file from an identified model or from the digital twin."""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path

import typer

from .common import Axis, fail

__all__ = ["register", "load_design_model", "summary_rows"]


class ControllerKind(str, Enum):
    aismc = "aismc"
    pid = "pid"
    smc = "smc"
    smc_pi = "smc-pi"


class Mode(str, Enum):
    lqr = "lqr"
    fixed_time = "fixed-time"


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


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    return str(v)


def summary_rows(gains, model=None) -> list[tuple[str, str, str]]:
    """(name, value, unit) rows describing a design"""
    from ..controllers.aismc import AISMCGains
    from ..controllers.pid import PIDGains
    from ..controllers.smc import SMCGains, SMCPIGains

    rows = [("sampling rate fs", f"{gains.fs:.6g}", "Hz")]
    if isinstance(gains, AISMCGains):
        g = gains
        Ts = 1.0 / g.fs
        rows += [("nominal law", g.mode, ""), ("bandwidth f_n", _fmt(g.f_n), "Hz"), ("damping zeta", _fmt(g.zeta), "-"),
                 ("LQR gains k1, k2", f"{g.lqr_gains[0]:.4g}, {g.lqr_gains[1]:.4g}", "1/s^2, 1/s"),
                 ("velocity observer", g.velocity_observer, ""),
                 ("observer pole p_o", f"{g.p_o:.4g} ({g.p_o / (2 * math.pi):.4g} Hz)", "rad/s"),
                 ("p_o T_s", _fmt(g.p_o * Ts), "-"),
                 ("layer gain a", _fmt(g.a), "1/s"), ("a T_s", _fmt(g.a * Ts), "-"), ("rho", _fmt(g.rho), "-"),
                 ("adaptive law", g.adaptive_law, ""),
                 ("K_hat(0), mu, K_max", f"{g.K0:.4g}, {g.mu:.4g}, {g.K_max:.4g}", "m/s^2"),
                 ("gamma", _fmt(g.gamma), "1/s^2"), ("l0", _fmt(g.l0), "-"), ("l1", _fmt(g.l1), "s/m"),
                 ("z bound", _fmt(g.z_bound * 1e6), "um"),
                 # Eq. (7) cancels the model's k x: a true stiffness lower by (k_model - k_true)/m ~ w_n^2 nulls
                 # the nominal loop's position gain (measured on the twin at 20 kHz: multi 0.55 per mille at
                 # the nominal k, 1.5 at -20 %, 11 at -25 %, 46 at -27 %)
                 ("stiffness overestimate that nulls the position gain, (f_n/f_1)^2",
                  _fmt(100 * (g.f_n / (math.sqrt(g.model.k / g.model.m) / (2 * math.pi))) ** 2), "%")]
        if g.mode == "fixed_time":
            rows += [("T_f, tau_min", f"{g.T_f * 1e3:.4g}, {g.tau_min * 1e3:.4g}", "ms"),
                     ("fixed-time Q from", _fmt(g.fixed_time_f_n), "Hz")]
    elif isinstance(gains, PIDGains):
        g = gains
        rows += [("K_P", _fmt(g.kp), "V/m"), ("K_I", _fmt(g.ki), "V/(m s)"), ("K_D", _fmt(g.kd), "V s/m"),
                 ("derivative filter", _fmt(g.derivative_cutoff), "Hz"),
                 ("model feedforward", _fmt(g.feedforward is not None), ""), ("anti-windup", _fmt(g.anti_windup), "")]
        if model is not None:
            from ..controllers.baselines import pid_margins

            for mg in pid_margins(g, model):
                rows.append((f"at stiffness {mg['stiffness']:.3g} N/m",
                             f"GM {mg['gm_db']:.3g} dB, PM {mg['pm_deg']:.3g} deg, M_s {mg['ms']:.3g}, "
                             f"crossover {mg['crossover_hz']:.3g} Hz, {'stable' if mg['stable'] else 'UNSTABLE'}", ""))
    else:
        pi = gains if isinstance(gains, SMCPIGains) else None
        g: SMCGains = gains.smc if pi is not None else gains
        rows += [("surface bandwidth w_s/2pi", _fmt(g.surface_bandwidth), "Hz"),
                 ("lambda1, lambda0", f"{g.lambda1:.4g}, {g.lambda0:.4g}", "1/s, 1/s^2"),
                 ("switching gain K", _fmt(g.K), "m/s^2"),
                 ("boundary layer phi", "0 (sign law)" if g.sign else _fmt(g.phi), "m/s"),
                 ("layer gain a = K/phi", "inf" if g.sign else _fmt(g.layer_gain), "1/s"),
                 ("observer pole p_o", f"{g.observer_pole:.4g} ({g.observer_pole / (2 * math.pi):.4g} Hz)", "rad/s"),
                 ("p_o T_s", _fmt(g.observer_pole / g.fs), "-")]
        if pi is not None:
            rows += [("inverse PI operators", str(pi.n_operators), ""), ("p0'", _fmt(pi.pi_p0), "-"),
                     ("offset", _fmt(pi.pi_offset), "V"),
                     ("identified over", f"{pi.span[0] * 1e6:.4g} - {pi.span[1] * 1e6:.4g}", "um")]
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


def design_cmd(
    model: str = typer.Argument(..., metavar="MODEL.json|twin",
                                help="identified model written by 'piezostage identify', or 'twin' for the digital twin"),
    controller: ControllerKind = typer.Option(..., "--controller", help="controller to design"),
    out: Path = typer.Option(..., "--out", help="controller file to write (JSON, replaced atomically)"),
    fs: float = typer.Option(20000.0, "--fs", help="sampling rate [Hz], 1e3 to 1e5"),
    mode: Mode = typer.Option(None, "--mode", help="AISMC nominal law (default lqr)"),
    bandwidth: float = typer.Option(None, "--bandwidth", help="nominal closed-loop natural frequency f_n [Hz] "
                                    "(aismc, smc, smc-pi: surface bandwidth) or target crossover (pid)"),
    observer_pole: float = typer.Option(None, "--observer-pole", help="force the HGO pole p_o/(2 pi) [Hz] (aismc)"),
    layer_gain: float = typer.Option(None, "--layer-gain", help="force the boundary-layer gain a [1/s] (aismc)"),
    sign: bool = typer.Option(False, "--sign", help="smc: pure sign law (variant B2-sign)"),
    span: str = typer.Option(None, "--span", help="smc-pi: operating displacement interval LO:HI in um (default 10:40)"),
    axis: Axis = typer.Option(Axis.x, "--axis", help="axis of the twin to design for"),
    seed: int = typer.Option(0, "--seed", help="design-time noise seed"),
):
    """Design a controller and write CONTROLLER.json (load it with piezostage.load_controller)."""
    from rich.console import Console
    from rich.table import Table

    from ..controllers.serialization import save_controller

    if not (math.isfinite(fs) and 1e3 <= fs <= 1e5):
        raise fail(f"--fs must be a sampling rate within [1000, 100000] Hz, got {fs!r}")
    if bandwidth is not None and not (math.isfinite(bandwidth) and bandwidth > 0):
        raise fail(f"--bandwidth must be a positive frequency in Hz, got {bandwidth!r}")
    kind = controller.value
    if mode is not None and kind != "aismc":
        raise fail(f"--mode applies to --controller aismc only (got --controller {kind})")
    if (observer_pole is not None or layer_gain is not None) and kind != "aismc":
        raise fail(f"--observer-pole and --layer-gain apply to --controller aismc only (got --controller {kind})")
    if sign and kind != "smc":
        raise fail(f"--sign applies to --controller smc only (got --controller {kind})")
    if span is not None and kind != "smc-pi":
        raise fail(f"--span applies to --controller smc-pi only (got --controller {kind})")
    for name, v in (("--observer-pole", observer_pole), ("--layer-gain", layer_gain)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise fail(f"{name} must be a positive number, got {v!r}")
    if seed < 0:
        raise fail(f"--seed must be >= 0, got {seed}")
    m = load_design_model(model)
    ax = axis.value
    if kind == "aismc":
        from ..controllers.design import design_aismc

        gains = design_aismc(m, fs=fs, mode="fixed_time" if mode is Mode.fixed_time else "lqr", bandwidth=bandwidth,
                             p_o=None if observer_pole is None else 2 * math.pi * observer_pole, a=layer_gain,
                             axis=ax, seed=seed)
    elif kind == "pid":
        from ..controllers.baselines import design_pid

        gains = design_pid(m, fs=fs, crossover=bandwidth, axis=ax)
    elif kind == "smc":
        from ..controllers.baselines import design_smc

        gains = design_smc(m, fs=fs, bandwidth=bandwidth, sign=sign, axis=ax)
    else:
        from ..controllers.baselines import design_smc_pi

        gains = design_smc_pi(m, fs=fs, bandwidth=bandwidth, span=_parse_span(span), axis=ax)
    source = "digital twin (nominal model + realism)" if model == "twin" else str(model)
    rows = summary_rows(gains, m)
    meta = {"model": source, "axis": ax, "command": {"controller": kind, "fs": fs, "mode": None if mode is None else mode.value,
                                                     "bandwidth": bandwidth, "observer_pole_hz": observer_pole,
                                                     "layer_gain": layer_gain, "sign": sign, "span_um": span, "seed": seed},
            "summary": [{"name": n, "value": v, "unit": u} for n, v, u in rows]}
    path = save_controller(gains, out, meta=meta)
    table = Table(title=f"{kind} design for {source}, axis {ax}")
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for n, v, u in rows:
        table.add_row(n, v, u)
    Console(width=110).print(table)
    typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    app.command("design")(design_cmd)
