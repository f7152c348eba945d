"""The supervisor: divergence and limit-cycle detection after any controller's step, and a safe action.

Every :class:`~piezostage.controllers.base.KernelController` runs its family's kernel and then the
compiled :func:`supervise` kernel, in :meth:`~piezostage.controllers.base.KernelController.step`,
in the fused simulation loops and in the exported C (translated from this source by
``deploy._c_translate``, bit-identical). Per sample, on a finite measurement y [m] and reference r [m]:

* tracking error: |r - y| > ``error_bound`` for ``error_time`` in a row (a loop that does not follow);
* position: y outside [``y_min``, ``y_max``] for ``range_time`` in a row (a loop that runs away);
* voltage activity: the exponential mean (time constant ``activity_time``) of the voltage's swings
  between reversals (at each reversal of the direction of u, the smaller of the last two monotone
  runs counts) above ``activity_bound`` [V per sample]: a loop that rings, a limit cycle, chattering,
  also one that bangs between the voltage limits; a step of the reference (a feedforward jump to a
  new target) is one swing, not activity;
* a watched controller quantity (a monitor, e.g. AISMC's adaptive gain ``K_hat`` or sliding variable
  ``s``): |value| > ``watch_bound`` for ``watch_time`` in a row.

The first check that fires *trips* the supervisor (latched until ``reset()``): from that sample on the
output is the safe action instead of the controller's voltage: ``"ramp"`` (default) moves the voltage
from the last value the stage received to ``u_rest`` at ``ramp_rate`` [V/s], so the stage comes to rest
inside its travel without a step that rings it; ``"hold"`` keeps the last value. The status (cause and
sample of the trip) is in the supervisor's state: :func:`piezostage.simulate` reports it as
``SimulationResult.tripped`` / ``trip_time``, ``simulate_batch`` as ``BatchResult.tripped``,
``RealTimeLoop`` in ``LoopResult.tripped`` and ``montecarlo`` counts the tripped draws.

Defaults (:meth:`Supervisor.default_for`) derive from the design: the travel of the nominal model
(:func:`~piezostage.models.statics.reachable_band`, lo..hi), the voltage range and the sampling rate:
y in [min(0, lo) - span/4, hi + span/4], |e| <= span/2 for 10 ms, activity <= 5 % of the voltage range
per sample over 1 ms, ramp to u_min over 10 ms per full range. A controller without a nominal model (a
PID without feedforward) keeps the activity check only. Measured on the twin at 20 kHz (``benchmarks/
bench_supervisor.py``): the nominal designs peak at an activity of 0.06 V per sample (limit 0.375) and
|e| <= 20 um (the 20 um transient step; limit 37 um).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .._validation import choice, real
from ..errors import ParameterError
from .layout import Layout

__all__ = ["Supervisor", "supervise", "TRIP_CAUSES", "ACTIONS", "SUP_PARAMS", "SUP_STATE"]

ACTIONS = ("ramp", "hold")
#: trip cause code (the supervisor state's STATUS) -> text
TRIP_CAUSES = {0: "", 1: "tracking error beyond its bound", 2: "position outside its range",
               3: "voltage activity beyond its bound (ringing or limit cycle)", 4: "watched quantity beyond its bound"}

# packed parameters and state of the supervisor kernel (binds _ON, ... here; the C enums SVP_*, SVS_*)
SUP_PARAMS = Layout("ON EMAX NE YLO YHI NY DUMAX ALPHA NACT WATCH WMAX NW ACTION UREST RATE", c_prefix="SVP_",
                    bind=globals())
SUP_STATE = Layout("STATUS KTRIP N CE CY CW ACT UP UO DIR SW SWP", c_prefix="SVS_", bind=globals())


@nb.njit(cache=True)
def supervise(q, w, y, r, u, watched):
    """one supervisor period after the controller's step: the voltage to apply [V]"""
    if q[_ON] == 0.0:
        return u
    n = w[_N]
    w[_N] = n + 1.0
    if w[_STATUS] == 0.0:
        if math.isfinite(y) and math.isfinite(r):
            # counters of consecutive samples beyond each bound
            if abs(r - y) > q[_EMAX]:
                w[_CE] += 1.0
            else:
                w[_CE] = 0.0
            if y < q[_YLO] or y > q[_YHI]:
                w[_CY] += 1.0
            else:
                w[_CY] = 0.0
            if abs(watched) > q[_WMAX]:
                w[_CW] += 1.0
            else:
                w[_CW] = 0.0
        if math.isfinite(u):
            # voltage activity: the exponential mean of the swings of the voltage between its reversals.
            # At each reversal of the direction of u, the smaller of the last two complete swings (monotone
            # runs) counts; 0 between reversals. A ringing or chattering loop (also one that bangs between
            # the voltage limits) reverses again and again with large swings; a step of the reference (a
            # feedforward jump, a MOV to a new target) is one large swing followed by a small settling one.
            if n > 0.0:
                du = u - w[_UP]
                rev = 0.0
                if du * w[_DIR] < 0.0:
                    rev = min(w[_SW], w[_SWP])
                    w[_SWP] = w[_SW]
                    w[_SW] = abs(du)
                    w[_DIR] = -w[_DIR]
                elif du != 0.0:
                    w[_SW] += abs(du)
                    if du > 0.0:
                        w[_DIR] = 1.0
                    else:
                        w[_DIR] = -1.0
                w[_ACT] += q[_ALPHA] * (rev - w[_ACT])
            w[_UP] = u
        cause = 0.0
        if q[_NE] > 0.0 and w[_CE] >= q[_NE]:
            cause = 1.0
        elif q[_NY] > 0.0 and w[_CY] >= q[_NY]:
            cause = 2.0
        elif q[_NACT] > 0.0 and w[_ACT] > q[_DUMAX]:
            cause = 3.0
        elif q[_NW] > 0.0 and w[_CW] >= q[_NW]:
            cause = 4.0
        if cause == 0.0:
            w[_UO] = u
            return u
        w[_STATUS] = cause
        w[_KTRIP] = n
    # safe action, from the last voltage the stage received
    uo = w[_UO]
    if q[_ACTION] == 0.0:
        lim = q[_RATE]
        if uo > q[_UREST] + lim:
            uo = uo - lim
        elif uo < q[_UREST] - lim:
            uo = uo + lim
        else:
            uo = q[_UREST]
    w[_UO] = uo
    return uo


@nb.njit(cache=True, inline="always")
def watched_value(q, s):
    """the controller state the supervisor watches (0 when it watches none)"""
    i = int(q[_WATCH])
    if i >= 0:
        return s[i]
    return 0.0


def _time(name, v) -> float:
    return real(name, v, nonnegative=True)


@dataclass(frozen=True, slots=True, kw_only=True)
class Supervisor:
    """Bounds and safe action of the supervisor (see the module docstring); a time of 0 switches
    that check off, ``enabled=False`` the whole supervisor (:meth:`off`)."""

    enabled: bool = True
    """supervise at all (False: the controller's voltage passes unchanged)"""
    error_bound: float = 40e-6
    """tracking-error bound |r - y| [m]"""
    error_time: float = 10e-3
    """time beyond ``error_bound`` in a row that trips [s] (0 = check off)"""
    y_min: float = -20e-6
    """lowest admissible measurement [m]"""
    y_max: float = 100e-6
    """highest admissible measurement [m]"""
    range_time: float = 0.5e-3
    """time outside [y_min, y_max] in a row that trips [s] (0 = check off)"""
    activity_bound: float = 0.375
    """bound of the mean voltage step |u_k - u_{k-1}| [V] (per sample)"""
    activity_time: float = 1e-3
    """time constant of that mean [s] (0 = check off)"""
    watch: str | None = None
    """monitor name of a controller quantity to bound (e.g. "K_hat"), None = none"""
    watch_bound: float = 0.0
    """bound of |watched quantity| [its unit]"""
    watch_time: float = 0.0
    """time beyond ``watch_bound`` in a row that trips [s] (0 = check off)"""
    action: str = "ramp"
    """safe action after a trip: "ramp" (to u_rest at ramp_rate) or "hold" (the last voltage)"""
    u_rest: float = 0.0
    """rest voltage of the ramp [V]"""
    ramp_rate: float = 750.0
    """ramp rate [V/s]"""

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"Supervisor.enabled must be True or False, got {self.enabled!r}")
        for name in ("error_bound", "activity_bound", "watch_bound"):
            object.__setattr__(self, name, real(name, getattr(self, name), nonnegative=True))
        for name in ("error_time", "range_time", "activity_time", "watch_time"):
            object.__setattr__(self, name, _time(name, getattr(self, name)))
        lo, hi = real("y_min", self.y_min), real("y_max", self.y_max)
        if hi <= lo:
            raise ParameterError(f"Supervisor: y_max must be > y_min, got y_min={lo!r}, y_max={hi!r} m")
        object.__setattr__(self, "y_min", lo)
        object.__setattr__(self, "y_max", hi)
        if self.watch is not None and not (isinstance(self.watch, str) and self.watch):
            raise ParameterError(f"Supervisor.watch must be a monitor name or None, got {self.watch!r}")
        object.__setattr__(self, "action", choice("action", self.action, ACTIONS))
        object.__setattr__(self, "u_rest", real("u_rest", self.u_rest))
        object.__setattr__(self, "ramp_rate", real("ramp_rate", self.ramp_rate, positive=True))

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def off(cls) -> "Supervisor":
        """a supervisor that never trips (the controller's voltage passes unchanged)"""
        return cls(enabled=False)

    @classmethod
    def default_for(cls, controller, **changes) -> "Supervisor":
        """the default supervisor of a controller or gain set of a registered family (see the module
        docstring), with ``changes`` (field values) applied"""
        from .registry import family_of

        gains = getattr(controller, "gains", controller)
        fam = family_of(type(gains))
        if fam is None:
            raise ParameterError(f"Supervisor.default_for needs a controller or gain set of a registered family, got "
                                 f"{type(controller).__name__}")
        params = controller.kernel.params if hasattr(controller, "kernel") else fam.make(gains).kernel.params
        return default_supervisor(gains, params, fam.params, **changes)

    # -- kernel data ------------------------------------------------------------------------------
    def pack(self, fs: float, monitors: dict | None = None) -> np.ndarray:
        """the packed parameters for a controller at ``fs`` [Hz] whose monitors are ``monitors``
        (name -> state index)"""
        q = np.zeros(SUP_PARAMS.size)
        q[_WATCH] = -1.0
        if not self.enabled:
            return q
        q[_ON] = 1.0

        def samples(t):
            return 0.0 if t == 0.0 else float(max(1, round(t * fs)))

        q[_EMAX], q[_NE] = self.error_bound, samples(self.error_time)
        q[_YLO], q[_YHI], q[_NY] = self.y_min, self.y_max, samples(self.range_time)
        q[_DUMAX], q[_NACT] = self.activity_bound, samples(self.activity_time)
        q[_ALPHA] = 0.0 if self.activity_time == 0.0 else -math.expm1(-1.0 / (fs * self.activity_time))
        if self.watch is not None and self.watch_time > 0.0:
            mons = dict(monitors or {})
            if self.watch not in mons:
                raise ParameterError(f"Supervisor.watch={self.watch!r} is not a monitor of this controller; its "
                                     f"monitors: {sorted(mons)}")
            q[_WATCH], q[_WMAX], q[_NW] = float(mons[self.watch]), self.watch_bound, samples(self.watch_time)
        q[_ACTION] = ACTIONS.index(self.action)
        q[_UREST] = self.u_rest
        q[_RATE] = self.ramp_rate / fs
        return q

    def state0(self) -> np.ndarray:
        """the initial supervisor state (not tripped; the last voltage is the rest voltage)"""
        w = np.zeros(SUP_STATE.size)
        w[_KTRIP] = -1.0
        w[_UO] = self.u_rest
        return w

    # -- files ------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready dict (SI units)"""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "Supervisor":
        """inverse of :meth:`to_dict`; unknown keys are an error"""
        if not isinstance(d, dict):
            raise ParameterError(f"supervisor must be an object, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ParameterError(f"unknown supervisor field(s) {unknown}; expected some of {sorted(names)}")
        return cls(**d)


def default_supervisor(gains, params, layout, **changes) -> Supervisor:
    """the default supervisor of a gain set whose packed parameters are ``params`` (``layout``): off
    when the layout names no voltage range (UMIN, UMAX)"""
    from ..models.statics import reachable_band
    from .serialization import _nominal_model

    if not ("UMIN" in layout.index and "UMAX" in layout.index):
        return Supervisor(enabled=False, **changes)
    u_lo, u_hi = float(params[layout["UMIN"]]), float(params[layout["UMAX"]])
    d = dict(activity_bound=0.05 * (u_hi - u_lo), u_rest=u_lo, ramp_rate=(u_hi - u_lo) / 10e-3)
    model = _nominal_model(gains) if dataclasses.is_dataclass(gains) else None
    if model is not None:
        lo, hi = reachable_band(model)
        span = hi - lo
        d.update(y_min=min(0.0, lo) - 0.25 * span, y_max=hi + 0.25 * span, error_bound=0.5 * span)
    else:
        d.update(error_time=0.0, range_time=0.0)
    d.update(changes)
    return Supervisor(**d)


def status_of(w) -> tuple[int, int]:
    """(cause code, sample of the trip or -1) of a supervisor state vector"""
    return int(w[_STATUS]), int(w[_KTRIP])
