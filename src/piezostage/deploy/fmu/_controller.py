"""The controller FMU: the exported C of any registered controller family behind the FMI 2.0 wrapper.

Variables (SI units, as the C export):

* inputs ``y`` [m] (measured displacement), ``r`` [m], ``r_dot`` [m/s], ``r_ddot`` [m/s^2] (start NaN =
  "not given": derived from the ``r`` samples, as ``Controller.step(y, r)``);
* output ``u`` [V]: the DAC voltage of the last ``fmi2DoStep``; ``monitor.NAME``: the family's monitors
  (adaptive gain, sliding variable, observer states, ...);
* read-only parameters (``calculatedParameter``): ``fs`` [Hz] and every design field (``design.f_n``,
  ``design.model.m``, ...) with its unit and description from the gain set's documentation.

Semantics: ``fmi2ExitInitializationMode`` and ``fmi2Reset`` (then initialisation) put the controller
in the state of ``Controller.reset()``; each ``fmi2DoStep(t_k, 1/fs)`` is one ``Controller.step`` on
the inputs set at t_k, and ``u`` is then the voltage to hold over [t_k, t_k+1). Before the first
step ``u`` is the family's safe voltage (``u_safe``, else ``u_min``, else 0).
"""

from __future__ import annotations

import math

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
    out.append(Var("fs", "Real", "calculatedParameter", "fixed", float(ctrl.gains.fs),
                   "sampling rate the controller was designed for (communication step 1/fs)", "Hz"))
    out += dataclass_vars(ctrl.gains, "design.")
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
    init = (f"    {cname}_reset(&m->st);\n    m->r[VR_U] = {_c(_u_start(fam, ctrl.kernel.params))};\n{mon_lines}")
    step = (f"    m->r[VR_U] = {cname}_step(&m->st, m->r[VR_Y], m->r[VR_R], m->r[VR_R_DOT], m->r[VR_R_DDOT]);\n"
            f"{mon_lines}")
    return build_fmu(path, identifier=name, model_name=f"piezostage {fam.name} controller",
                     description=f"{fam.label} at fs = {ctrl.gains.fs:g} Hz: y, r [m] -> u [V] (piezostage)",
                     variables=variables, dt=ctrl.dt, what=f"{fam.name} controller", kind="controller",
                     extra_sources={f"{cname}.h": header, f"{cname}.c": source}, includes=(f"{cname}.h",),
                     fields=f"    {cname}_state st;", init=init, step=step, cc=cc)


def _c(v: float) -> str:
    from .._c_translate import c_literal

    return c_literal(v)
