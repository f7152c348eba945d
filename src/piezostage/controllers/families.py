"""The built-in controller families: the paper's AISMC and the baselines B1-B3 of METHOD §5.

One :func:`~piezostage.controllers.registry.register` call per family; the family's module holds its
gains, controller, kernel and layouts. The summary rows (``piezostage design``, controller files) and
the derived lines of the C header live here beside the registration.

Each record's design is the family's rule design at this layer; the designs that run the simulator (the
AISMC's bandwidth search, B3's open-loop record) are provided above it, in :mod:`piezostage.tuning`
(``tuning.family(name)`` is the record with them in place).

After adding a built-in family here, regenerate the integer dispatch of the cached simulation loop
with ``python -m piezostage.controllers._dispatch_gen`` (tests/controllers/test_registry.py checks it).
"""

from __future__ import annotations

import math

from . import aismc, pid, smc
from .registry import ControllerFamily, register

__all__ = ["BUILTIN", "fmt"]


def fmt(v) -> str:
    """a value for a summary row: 4 significant digits, yes/no for booleans"""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    return str(v)


# ------------------------------------------------------------------------------------------------
# summaries: (name, value, unit) rows after the common "sampling rate" row
# ------------------------------------------------------------------------------------------------
def _aismc_summary(g: aismc.AISMCGains, model=None) -> list:
    Ts = 1.0 / g.fs
    rows = [("nominal law", g.mode, ""), ("bandwidth f_n", fmt(g.f_n), "Hz"), ("damping zeta", fmt(g.zeta), "-"),
            ("LQR gains k1, k2", f"{g.lqr_gains[0]:.4g}, {g.lqr_gains[1]:.4g}", "1/s^2, 1/s"),
            ("velocity observer", g.velocity_observer, ""),
            ("observer pole p_o", f"{g.p_o:.4g} ({g.p_o / (2 * math.pi):.4g} Hz)", "rad/s"),
            ("p_o T_s", fmt(g.p_o * Ts), "-"),
            ("layer gain a", fmt(g.a), "1/s"), ("a T_s", fmt(g.a * Ts), "-"), ("rho", fmt(g.rho), "-"),
            ("adaptive law", g.adaptive_law, ""),
            ("K_hat(0), mu, K_max", f"{g.K0:.4g}, {g.mu:.4g}, {g.K_max:.4g}", "m/s^2"),
            ("gamma", fmt(g.gamma), "1/s^2"), ("l0", fmt(g.l0), "-"), ("l1", fmt(g.l1), "s/m"),
            ("z bound", fmt(g.z_bound * 1e6), "um"),
            # Eq. (7) cancels the model's k x: a true stiffness lower by (k_model - k_true)/m ~ w_n^2 nulls
            # the nominal loop's position gain (measured on the twin at 20 kHz: multi 0.55 per mille at
            # the nominal k, 1.5 at -20 %, 11 at -25 %, 46 at -27 %)
            ("stiffness overestimate that nulls the position gain, (f_n/f_1)^2",
             fmt(100 * (g.f_n / (math.sqrt(g.model.k / g.model.m) / (2 * math.pi))) ** 2), "%"),
            ("design variant, purpose", f"{g.variant}, {g.purpose}", "")]
    if g.mode == "fixed-time":
        rows += [("T_f, tau_min", f"{g.T_f * 1e3:.4g}, {g.tau_min * 1e3:.4g}", "ms"),
                 ("fixed-time Q from", fmt(g.fixed_time_f_n), "Hz")]
    return rows


def _aismc_c_notes(g: aismc.AISMCGains) -> list:
    k1, k2 = g.lqr_gains
    lines = [f"(derived) LQR gains k1 = {k1!r} [1/s^2], k2 = {k2!r} [1/s]"]
    if g.mode == "fixed-time":
        lines.append(f"(derived) fixed-time gain table: {g.gain_table().shape[0]} samples, then LQR")
    return lines


def _pid_summary(g: pid.PIDGains, model=None) -> list:
    rows = [("K_P", fmt(g.kp), "V/m"), ("K_I", fmt(g.ki), "V/(m s)"), ("K_D", fmt(g.kd), "V s/m"),
            ("derivative filter", fmt(g.derivative_cutoff), "Hz"),
            ("model feedforward", fmt(g.feedforward is not None), ""), ("anti-windup", fmt(g.anti_windup), "")]
    if model is not None:
        from .baselines import pid_margins

        for mg in pid_margins(g, model):
            rows.append((f"at stiffness {mg['stiffness']:.3g} N/m",
                         f"GM {mg['gm_db']:.3g} dB, PM {mg['pm_deg']:.3g} deg, M_s {mg['ms']:.3g}, "
                         f"crossover {mg['crossover_hz']:.3g} Hz, {'stable' if mg['stable'] else 'UNSTABLE'}", ""))
    return rows


def _smc_summary(g: smc.SMCGains, model=None) -> list:
    return [("surface bandwidth w_s/2pi", fmt(g.surface_bandwidth), "Hz"),
            ("lambda1, lambda0", f"{g.lambda1:.4g}, {g.lambda0:.4g}", "1/s, 1/s^2"),
            ("switching gain K", fmt(g.K), "m/s^2"),
            ("boundary layer phi", "0 (sign law)" if g.sign else fmt(g.phi), "m/s"),
            ("layer gain a = K/phi", "inf" if g.sign else fmt(g.layer_gain), "1/s"),
            ("observer pole p_o", f"{g.observer_pole:.4g} ({g.observer_pole / (2 * math.pi):.4g} Hz)", "rad/s"),
            ("p_o T_s", fmt(g.observer_pole / g.fs), "-")]


def _smc_pi_summary(g: smc.SMCPIGains, model=None) -> list:
    return _smc_summary(g.smc, model) + [
        ("inverse PI operators", str(g.n_operators), ""), ("p0'", fmt(g.pi_p0), "-"), ("offset", fmt(g.pi_offset), "V"),
        ("identified over", f"{g.span[0] * 1e6:.4g} - {g.span[1] * 1e6:.4g}", "um")]


# ------------------------------------------------------------------------------------------------
# registrations (this order is the order of tables, legends and the CLI's choices)
# ------------------------------------------------------------------------------------------------
BUILTIN = (
    register(ControllerFamily(
        name="aismc", label="AISMC (proposed)", gains=aismc.AISMCGains, controller=aismc.AISMC,
        kernel=aismc.aismc_step, params=aismc.PARAMS, state=aismc.STATE, monitors=aismc.MONITORS,
        design="piezostage.controllers.design:design_aismc_rules", color="#d62728", emphasis=True,
        summary=_aismc_summary, c_notes=_aismc_c_notes,
        description="adaptive integral sliding-mode control with dual-observer hysteresis compensation (the paper)")),
    register(ControllerFamily(
        name="pid", label="PID + FF (B1)", gains=pid.PIDGains, controller=pid.PID, kernel=pid.pid_step,
        params=pid.PARAMS, state=pid.STATE, monitors=pid.MONITORS,
        design="piezostage.controllers.baselines:design_pid", color="#1f77b4", aliases={"bandwidth": "crossover"},
        summary=_pid_summary, description="PID with filtered derivative and model feedforward (B1)")),
    register(ControllerFamily(
        name="smc", label="SMC (B2)", gains=smc.SMCGains, controller=smc.SMC, kernel=smc.smc_step,
        params=smc.PARAMS, state=smc.STATE, monitors=smc.MONITORS,
        design="piezostage.controllers.baselines:design_smc", color="#2ca02c", summary=_smc_summary,
        description="conventional sliding-mode control with fixed gain (B2)")),
    register(ControllerFamily(
        name="smc-pi", label="SMC + inv. PI (B3)", gains=smc.SMCPIGains, controller=smc.SMCPI,
        kernel=smc.smc_pi_step, params=smc.PI_PARAMS, state=smc.STATE, monitors=smc.MONITORS,
        design="piezostage.controllers.baselines:design_smc_pi", color="#9467bd",
        summary=_smc_pi_summary,
        description="B2 with inverse Prandtl-Ishlinskii feedforward (B3)")),
)
