"""The controller FMU: the exported C of any registered controller family behind the FMI 2.0 wrapper.

Variables (SI units, as the C export):

* inputs ``y`` [m] (measured displacement), ``r`` [m], ``r_dot`` [m/s], ``r_ddot`` [m/s^2] (start NaN =
  "not given": derived from the ``r`` samples, as ``Controller.step(y, r)``);
* output ``u`` [V]: the DAC voltage of the last ``fmi2DoStep``; ``monitor.NAME``: the family's monitors
  (adaptive gain, sliding variable, observer states, ...); ``supervisor.trip_cause`` (0 = not tripped, else
  the code of ``piezostage.controllers.supervisor.TRIP_CAUSES``) and ``supervisor.trip_time`` [s] (NaN when
  not tripped), as ``Controller.trip_cause`` / ``trip_time``;
* read-only parameters (``calculatedParameter``): ``fs`` [Hz], every design field (``design.f_n``,
  ``design.model.m``, ...), the supervisor's settings (``supervisor.*``) and the repetitive stage's
  (``repetitive.enabled``, and ``repetitive.*`` when it is on), each with its unit and description
  from the documentation of its field.

The FMU runs what ``Controller.step()`` runs: the repetitive stage (when on), the family's kernel and
the supervisor (the C export's ``NAME_step``).

Semantics: ``fmi2ExitInitializationMode`` and ``fmi2Reset`` (then initialisation) put the controller
in the state of ``Controller.reset()``; each ``fmi2DoStep(t_k, 1/fs)`` is one ``Controller.step`` on
the inputs set at t_k, and ``u`` is then the voltage to hold over [t_k, t_k+1). Before the first
step ``u`` is the family's safe voltage (``u_safe``, else ``u_min``, else 0).
"""

from __future__ import annotations

import math

from ...controllers.supervisor import TRIP_CAUSES
from ..c_export import _check_name, _resolve, c_source
from ._package import Var, build_fmu, c_ident, dataclass_vars

__all__ = ["export_controller_fmu", "controller_variables"]

_INPUTS = (("y", "m", 0.0, "measured displacement y(t_k)"),
           ("r", "m", 0.0, "reference r(t_k)"),
           ("r_dot", "m/s", math.nan, "reference velocity; NaN = not given (backward difference of the r samples)"),
           ("r_ddot", "m/s^2", math.nan, "reference acceleration; NaN = not given (backward difference of r_dot)"))


def _u_start(fam, params) -> float:
    lay = fam.params
    for key in ("USAFE", "UMIN"):
        if key in lay.index:
            return float(params[lay[key]])
    return 0.0


def controller_variables(fam, ctrl) -> list:
    """the FMU's variables for controller ``ctrl`` of family ``fam`` (value references not assigned yet)"""
    bundle = ctrl.kernel
    out = [Var(n, "Real", "input", "discrete", v, d, u) for n, u, v, d in _INPUTS]
    out.append(Var("u", "Real", "output", "discrete", _u_start(fam, bundle.params),
                   "DAC voltage to hold over [t_k, t_k+1) [V]", "V"))
    for m in bundle.monitors:
        out.append(Var(f"monitor.{m}", "Real", "output", "discrete", float(bundle.state0[bundle.monitors[m]]),
                       f"monitor {m} of the {fam.name} controller (state slot {bundle.monitors[m]}) after the step"))
    causes = "; ".join(f"{k} {v}" for k, v in TRIP_CAUSES.items() if k)
    out.append(Var("supervisor.trip_cause", "Integer", "output", "discrete", 0,
                   f"why the supervisor tripped (then its safe action drives u until reset): 0 = it has not; {causes}"))
    out.append(Var("supervisor.trip_time", "Real", "output", "discrete", math.nan,
                   "time of the supervisor's trip since initialisation or reset [s] (NaN when it has not tripped)", "s"))
    out.append(Var("fs", "Real", "calculatedParameter", "fixed", float(ctrl.gains.fs),
                   "sampling rate the controller was designed for (communication step 1/fs)", "Hz"))
    out += dataclass_vars(ctrl.gains, "design.")
    out += dataclass_vars(ctrl.supervisor, "supervisor.")
    rc = ctrl.repetitive
    out.append(Var("repetitive.enabled", "Boolean", "calculatedParameter", "fixed", rc is not None,
                   "the repetitive stage is on (it adds the learned correction to the reference)"))
    if rc is not None:
        out += dataclass_vars(rc, "repetitive.")
    return out


def export_controller_fmu(controller, path, *, identifier: str | None = None, cc: str | None = None):
    """Write the FMI 2.0 co-simulation FMU of ``controller`` (a controller or gain set of any registered
    family) to ``path`` (``.fmu``, atomically); returns an :class:`~piezostage.deploy.fmu.FMUExport`.

    ``identifier``: the FMU's model identifier and C prefix (default ``piezo_<kind>``). The binary is
    built for this machine with the system C compiler (``cc``: default $CC, cc, gcc, clang); the
    sources are in the archive. Raises DeployError without a compiler.
    """
    fam, ctrl = _resolve(controller)
    name = _check_name(identifier or "piezo_" + c_ident(fam.name).lower())
    cname = f"{name}_ctrl"
    header, source = c_source(ctrl, cname)
    variables = controller_variables(fam, ctrl)
    mons = list(ctrl.kernel.monitors)
    mon_lines = "\n".join(f"    m->r[VR_{c_ident('monitor.' + mn)}] = {cname}_monitor(&m->st, {j});"
                          for j, mn in enumerate(mons))
    # the trip outputs as Controller.trip_cause / trip_time: k_trip * dt when tripped, else NaN
    trip = (f"    m->i[VR_SUPERVISOR_TRIP_CAUSE] = {cname}_trip_cause(&m->st);\n"
            f"    m->r[VR_SUPERVISOR_TRIP_TIME] = m->i[VR_SUPERVISOR_TRIP_CAUSE] != 0 ? "
            f"(double){cname}_trip_sample(&m->st) * MODEL_DT : NAN;")
    init = (f"    {cname}_reset(&m->st);\n    m->r[VR_U] = {_c(_u_start(fam, ctrl.kernel.params))};\n{mon_lines}\n{trip}")
    step = (f"    m->r[VR_U] = {cname}_step(&m->st, m->r[VR_Y], m->r[VR_R], m->r[VR_R_DOT], m->r[VR_R_DDOT]);\n"
            f"{mon_lines}\n{trip}")
    return build_fmu(path, identifier=name, model_name=f"piezostage {fam.name} controller",
                     description=f"{fam.label} at fs = {ctrl.gains.fs:g} Hz: y, r [m] -> u [V] (piezostage)",
                     variables=variables, dt=ctrl.dt, what=f"{fam.name} controller", kind="controller",
                     extra_sources={f"{cname}.h": header, f"{cname}.c": source}, includes=(f"{cname}.h",),
                     fields=f"    {cname}_state st;", init=init, step=step, cc=cc)


def _c(v: float) -> str:
    from ...controllers._translate import c_literal

    return c_literal(v)
