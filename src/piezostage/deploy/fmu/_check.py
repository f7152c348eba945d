"""Checks of exported FMUs by an independent FMI importer (FMPy: ``pip install piezostage[fmu]``).

* :func:`validate_fmu`: FMPy's validation of the archive and its ``modelDescription.xml``;
* :class:`FMUSlave`: an FMU loaded and driven through FMPy's FMI 2.0 co-simulation binding
  (instantiate, initialise, set / get by variable name, ``do_step``);
* :func:`run_controller_fmu`: a controller FMU over given input sequences;
* :func:`cosimulate`: a controller FMU in closed loop with a plant FMU, a master loop written on
  FMPy alone. At each communication point t_k: the plant's y(t_k) and the reference go into the
  controller, its ``fmi2DoStep`` gives u_k, u_k goes into the plant, whose ``fmi2DoStep``
  integrates [t_k, t_k+1) (the order of ``simulate``'s sampled-data loop).
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..base import DeployError

__all__ = ["validate_fmu", "FMUSlave", "run_controller_fmu", "cosimulate", "CosimResult"]


def _fmpy():
    try:
        import fmpy  # noqa: F401
    except ImportError:
        raise DeployError("checking an FMU needs FMPy: pip install 'piezostage[fmu]' (or pip install fmpy)") from None
    import fmpy

    return fmpy


def validate_fmu(path) -> list[str]:
    """FMPy's validation problems of the FMU ``path`` (archive, schema, and the model description with its
    variable names and model structure checked); an empty list: it is valid"""
    _fmpy()
    from fmpy.validation import validate_fmu as _validate

    from fmpy import read_model_description
    from fmpy.validation import validate_model_description

    if not Path(path).is_file():
        raise DeployError(f"FMU {str(path)!r} does not exist")
    problems = list(_validate(str(path)))
    if not problems:  # the stricter checks too: structured variable names, the model structure
        md = read_model_description(str(path), validate=False)
        problems = list(validate_model_description(md, validate_variable_names=True, validate_model_structure=True))
    return problems


class FMUSlave:
    """An FMI 2.0 co-simulation FMU loaded through FMPy (use as a context manager, or call close()).

    ``parameters``: {name: value} set before initialisation (Real, Integer or Boolean variables).
    """

    def __init__(self, path, *, instance: str = "instance", parameters: dict | None = None, start_time: float = 0.0):
        fmpy = _fmpy()
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.md = fmpy.read_model_description(str(self.path))
        if self.md.coSimulation is None:
            raise DeployError(f"{str(self.path)!r} is not a co-simulation FMU")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dt = float(self.md.defaultExperiment.stepSize)
        self._dir = fmpy.extract(str(self.path))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate()
        self.time = float(start_time)
        self.steps = 0
        self._start = float(start_time)
        try:
            self.fmu.setupExperiment(startTime=self.time)
            self.fmu.enterInitializationMode()
            for name, value in (parameters or {}).items():
                self.set(name, value)
            self.fmu.exitInitializationMode()
        except BaseException:
            self.close()
            raise

    def vr(self, names) -> list[int]:
        try:
            return [self.vars[n].valueReference for n in names]
        except KeyError as exc:
            raise DeployError(f"FMU {self.path.name!r} has no variable {exc.args[0]!r}") from None

    def set(self, name: str, value) -> None:
        v = self.vars.get(name)
        if v is None:
            raise DeployError(f"FMU {self.path.name!r} has no variable {name!r}")
        {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
         "Boolean": self.fmu.setBoolean}[v.type]([v.valueReference], [value])

    def get(self, name: str):
        v = self.vars[name]
        return {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean,
                "String": self.fmu.getString}[v.type]([v.valueReference])[0]

    def do_step(self) -> None:
        """one communication step of the FMU's fixed step size"""
        self.fmu.doStep(currentCommunicationPoint=self.time, communicationStepSize=self.dt)
        self.steps += 1
        self.time = self._start + self.steps * self.dt

    def reset(self, parameters: dict | None = None) -> None:
        """fmi2Reset, then initialisation again (``parameters`` set in between)"""
        self.fmu.reset()
        self.time, self.steps = self._start, 0
        self.fmu.setupExperiment(startTime=self.time)
        self.fmu.enterInitializationMode()
        for name, value in (parameters or {}).items():
            self.set(name, value)
        self.fmu.exitInitializationMode()

    def close(self) -> None:
        if self.fmu is not None:
            try:
                self.fmu.terminate()
            except Exception:  # noqa: BLE001 - an FMU in its error state only accepts fmi2FreeInstance (FMI 2.0)
                pass
            finally:
                self.fmu.freeInstance()
                self.fmu = None
                shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_controller_fmu(path, y, r, r_dot=None, r_ddot=None, *, monitors: bool = True) -> tuple[np.ndarray, dict]:
    """run a controller FMU over the samples ``y``, ``r`` [m] (``r_dot``, ``r_ddot``: None or NaN = not
    given) through FMPy; returns (u (n,) [V], {monitor: (n,)})"""
    y = np.asarray(y, dtype=float).ravel()
    n = y.shape[0]

    def col(v):
        return np.full(n, math.nan) if v is None else np.asarray(v, dtype=float).ravel()

    r, rd, rdd = col(r), col(r_dot), col(r_ddot)
    with FMUSlave(path, instance="controller") as c:
        mons = [name for name in c.vars if name.startswith("monitor.")] if monitors else []
        vin = c.vr(["y", "r", "r_dot", "r_ddot"])
        vout = c.vr(["u", *mons])
        out = np.empty((n, len(vout)))
        set_real, get_real = c.fmu.setReal, c.fmu.getReal
        for k in range(n):
            set_real(vin, [y[k], r[k], rd[k], rdd[k]])
            c.do_step()
            out[k] = get_real(vout)
    return out[:, 0].copy(), {m[len("monitor."):]: out[:, j + 1].copy() for j, m in enumerate(mons)}


@dataclass(frozen=True)
class CosimResult:
    """A closed loop of two FMUs (one axis): samples at t_k = k / fs."""

    t: np.ndarray
    r: np.ndarray
    """reference [m]"""
    y: np.ndarray
    """measured displacement the controller saw [m]"""
    u: np.ndarray
    """controller output [V] (before the plant's input chain)"""
    u_dac: np.ndarray
    """voltage the plant held over [t_k, t_k+1) [V] (after its input chain: ``simulate``'s ``u``)"""
    x: np.ndarray
    """true displacement [m]"""
    fs: float


def cosimulate(controller_fmu, plant_fmu, reference, *, duration: float, plant_parameters: dict | None = None,
               external_force=None) -> CosimResult:
    """Run the controller FMU against the plant FMU for ``duration`` [s] on ``reference`` (a Signal in
    m, or an (n, 3) array of value and derivatives), driven by FMPy alone; see the module docstring.
    ``plant_parameters``: e.g. {"seed": 3, "noise_rms": 0.0}; ``external_force``: None or (n,) [N], the
    plant's ``f_ext`` over [t_k, t_k+1) (as ``simulate``'s ``external_force``). Both FMUs must have the
    same step."""
    from ...signals.base import Signal

    with FMUSlave(controller_fmu, instance="controller") as c, \
            FMUSlave(plant_fmu, instance="plant", parameters=plant_parameters) as p:
        if abs(c.dt - p.dt) > 1e-12 * c.dt:
            raise DeployError(f"the controller FMU steps at {1 / c.dt:g} Hz, the plant FMU at {1 / p.dt:g} Hz; "
                              "export them at one rate")
        dt = c.dt
        n = int(round(duration / dt))
        if n < 1:
            raise DeployError(f"duration {duration!r} s is shorter than one step ({dt:g} s)")
        R = reference.sample(n, dt) if isinstance(reference, Signal) else np.asarray(reference, dtype=float)[:n]
        if R.shape != (n, 3):
            raise DeployError(f"reference must be a Signal or an ({n}, 3) array, got shape {R.shape}")
        F = None
        if external_force is not None:
            F = np.asarray(external_force, dtype=float).reshape(-1)
            if F.shape != (n,) or not np.all(np.isfinite(F)):
                raise DeployError(f"external_force must be ({n},) finite values [N], got shape "
                                  f"{np.shape(external_force)}")
        c_in, c_u = c.vr(["y", "r", "r_dot", "r_ddot"]), c.vr(["u"])
        p_u, p_out, p_dac = p.vr(["u"]), p.vr(["y", "x"]), p.vr(["u_dac"])
        p_uf = p.vr(["u", "f_ext"])
        y, u, x, ua = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        for k in range(n):
            yk, xk = p.fmu.getReal(p_out)
            c.fmu.setReal(c_in, [yk, R[k, 0], R[k, 1], R[k, 2]])
            c.do_step()
            uk = c.fmu.getReal(c_u)[0]
            if F is None:
                p.fmu.setReal(p_u, [uk])
            else:
                p.fmu.setReal(p_uf, [uk, F[k]])
            p.do_step()
            y[k], u[k], x[k], ua[k] = yk, uk, xk, p.fmu.getReal(p_dac)[0]
    return CosimResult(t=np.arange(n) * dt, r=R[:, 0].copy(), y=y, u=u, u_dac=ua, x=x, fs=1.0 / dt)
