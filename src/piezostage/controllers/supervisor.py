"""The supervisor: divergence and limit-cycle detection after any controller's step, and a safe action.

Every :class:`~piezostage.controllers.base.KernelController` runs its family's kernel and then the
compiled :func:`supervise` kernel, in :meth:`~piezostage.controllers.base.KernelController.step`,
in the fused simulation loops and in the exported C (translated from this source by
``controllers._translate``, bit-identical). Per sample, on a finite measurement y [m] and reference r [m]:

* tracking error: |r - y| > ``error_bound`` for ``error_time`` in a row (a loop that does not follow);
* position: y outside [``y_min``, ``y_max``] for ``range_time`` in a row (a loop that runs away);
* voltage activity: the exponential mean (time constant ``activity_time``) of the voltage's swings
  between reversals (at each reversal of the direction of u, the smaller of the last two monotone
  runs counts, in full when both runs are shorter than ``activity_time`` and in proportion
  ``activity_time`` / the longer run otherwise) above ``activity_bound`` [V per sample]: a loop that
  rings, a limit cycle, chattering, also one that bangs between the voltage limits; a step of the
  reference (a feedforward jump to a new target) is one swing, not activity, and neither is the smooth
  turn of a tracked reference (without noise in u, a 20 Hz sine's turn is two runs of volts each);
* a watched controller quantity (a monitor, e.g. AISMC's adaptive gain ``K_hat`` or sliding variable
  ``s``): |value| > ``watch_bound`` for ``watch_time`` in a row;
* pinned output: the controller's voltage at ``u_min`` or ``u_max`` for ``pin_time`` in a row while the
  error asks for the other direction (at u_min with r - y > ``pin_error``, at u_max with r - y <
  -``pin_error``: a sign error, which leaves the stage at rest against a limit with the tracking error
  below its bound) or |r - y| exceeds its value at the start of that stretch by more than ``pin_error``
  (the output pushes as far as it can and the error runs away). A saturated loop that catches up (a
  large step, also one that overshoots against the limit) or rests against it (a reference out of
  reach) does not trip.

The first check that fires *trips* the supervisor (latched until ``reset()``): from that sample on the
output is the safe action instead of the controller's voltage: ``"ramp"`` (default) moves the voltage
from the last value the stage received to ``u_rest`` at ``ramp_rate`` [V/s], so the stage comes to rest
inside its travel without a step that rings it; ``"hold"`` keeps the last value; ``"integral"`` is a
conservative controller: u += ``safe_gain`` (``safe_position`` - y) / fs per sample, each step at most
``ramp_rate`` / fs, clipped to [u_min, u_max] (held on a non-finite y), from the last value; it needs only
the sign of the stage's static gain, and it brings a loop whose controller failed (a sign error, a
design far too aggressive) to a known position. The status (cause and
sample of the trip) is in the supervisor's state: :func:`piezostage.simulate` reports it as
``SimulationResult.tripped`` / ``trip_time``, ``simulate_batch`` as ``BatchResult.tripped``,
``RealTimeLoop`` in ``LoopResult.tripped`` and ``monte_carlo`` (CLI ``monte-carlo``) counts the tripped draws.

Defaults (:meth:`Supervisor.default_for`) derive from the design: the travel of the nominal model
(:func:`~piezostage.models.statics.reachable_band`, lo..hi), the voltage range and the sampling rate:
y in [min(0, lo) - span/4, hi + span/4], |e| <= span/2 for 10 ms, activity <= 5 % of the voltage range
per sample over 1 ms, ramp to u_min over 10 ms per full range, pinned output for 2 ms with a margin of
span/8 (a loop that brakes at a limit, the error a few um the other way, is not a fault: span/40 tripped
the B2 SMC on a plant with -30 % stiffness, which it still tracks at 50 per mille), integral action to the middle of the travel with a 5 Hz crossover (``SAFE_CROSSOVER``) on the
static gain span / voltage range. A controller without a nominal model (a PID without feedforward) keeps
the activity check only. Measured on the twin at 20 kHz (``benchmarks/
bench_supervisor.py``): the nominal designs peak at an activity of 0.06 V per sample (limit 0.375) and
|e| <= 20 um (the 20 um transient step; limit 37 um).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .._validation import dataclass_kwargs, choice, real
from ..errors import ParameterError
from .layout import Layout

__all__ = ["Supervisor", "supervise", "TRIP_CAUSES", "ACTIONS", "SUP_PARAMS", "SUP_STATE"]

ACTIONS = ("ramp", "hold", "integral")
#: crossover of the default integral safe action [Hz]: far below the first resonance, so that the loop is
#: stable on any stage near the model (the static gain span / voltage range; hysteresis changes it little)
SAFE_CROSSOVER = 5.0
#: trip cause code (the supervisor state's STATUS) -> text
TRIP_CAUSES = {0: "", 1: "tracking error beyond its bound", 2: "position outside its range",
               3: "voltage activity beyond its bound (ringing or limit cycle)", 4: "watched quantity beyond its bound",
               5: "output pinned at a voltage limit while the error grows or asks for the other direction"}

# packed parameters and state of the supervisor kernel (binds _ON, ... here; the C enums SVP_*, SVS_*)
SUP_PARAMS = Layout("ON EMAX NE YLO YHI NY DUMAX ALPHA NACT WATCH WMAX NW ACTION UREST RATE "
                    "UMINS UMAXS ULO UHI NP EPIN KIS RSAFE", c_prefix="SVP_", bind=globals())
SUP_STATE = Layout("STATUS KTRIP N CE CY CW ACT UP UO DIR SW SWP LN LNP CP PS EP", c_prefix="SVS_", bind=globals())


@nb.njit(cache=True)
def supervise(q, w, y, r, u, watched):
    """one supervisor period after the controller's step: the voltage to apply [V]"""
    if q[_ON] == 0.0:
        return u
    n = w[_N]
    w[_N] = n + 1.0
    if w[_STATUS] == 0.0:
        pinned_bad = False
        if math.isfinite(y) and math.isfinite(r):
            e = r - y
            ae = abs(e)
            # counters of consecutive samples beyond each bound
            if ae > q[_EMAX]:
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
            # pinned output: the controller's voltage at one of its limits (side -1 / +1); the stretch at the
            # same limit is counted and |e| at its start kept. Bad while pinned: the error asks for the other
            # direction (at the lower limit with r - y > pin_error, at the upper with r - y < -pin_error: a
            # sign error) or |e| exceeds its value at the start by more than pin_error (the output pushes as
            # hard as it can and the error is larger than when it began; a stage that overshoots against
            # the limit and settles back is not)
            side = 0.0
            if u <= q[_ULO]:
                side = -1.0
            elif u >= q[_UHI]:
                side = 1.0
            if side == 0.0:
                w[_CP] = 0.0
            elif side == w[_PS] and w[_CP] > 0.0:
                w[_CP] += 1.0
            else:
                w[_CP] = 1.0
                w[_EP] = ae
            w[_PS] = side
            if side != 0.0 and (side * e < -q[_EPIN] or ae > w[_EP] + q[_EPIN]):
                pinned_bad = True
        if math.isfinite(u):
            # voltage activity: the exponential mean of the swings of the voltage between its reversals.
            # At each reversal of the direction of u, the smaller of the last two complete swings (monotone
            # runs) counts; 0 between reversals. A ringing or chattering loop (also one that bangs between
            # the voltage limits) reverses again and again with large swings; a step of the reference (a
            # feedforward jump, a MOV to a new target) is one large swing followed by a small settling one.
            # The run lengths LN, LNP [samples] (plateaus included) weigh the slow reversals down.
            if n > 0.0:
                du = u - w[_UP]
                rev = 0.0
                if du * w[_DIR] < 0.0:
                    rev = min(w[_SW], w[_SWP])
                    # a reversal of runs longer than activity_time (the smooth turn of a tracked reference,
                    # a slow drift) counts in proportion activity_time / run: activity is fast reversal
                    slow = max(w[_LN], w[_LNP])
                    if slow > q[_NACT]:
                        rev = rev * (q[_NACT] / slow)
                    w[_SWP] = w[_SW]
                    w[_SW] = abs(du)
                    w[_LNP] = w[_LN]
                    w[_LN] = 1.0
                    w[_DIR] = -w[_DIR]
                else:
                    w[_LN] += 1.0
                    if du != 0.0:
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
        elif q[_NP] > 0.0 and w[_CP] >= q[_NP] and pinned_bad:
            cause = 5.0
        if cause == 0.0:
            w[_UO] = u
            return u
        w[_STATUS] = cause
        w[_KTRIP] = n
    # safe action, from the last voltage the stage received
    uo = w[_UO]
    act = q[_ACTION]
    if act == 0.0:  # ramp to the rest voltage
        lim = q[_RATE]
        if uo > q[_UREST] + lim:
            uo = uo - lim
        elif uo < q[_UREST] - lim:
            uo = uo + lim
        else:
            uo = q[_UREST]
    elif act == 2.0 and math.isfinite(y):  # integral-only loop to the safe position, rate-limited, clipped
        du = q[_KIS] * (q[_RSAFE] - y)
        lim = q[_RATE]
        if du > lim:
            du = lim
        elif du < -lim:
            du = -lim
        uo = uo + du
        if uo > q[_UMAXS]:
            uo = q[_UMAXS]
        elif uo < q[_UMINS]:
            uo = q[_UMINS]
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
    u_min: float = 0.0
    """lowest voltage the controller outputs [V] (its limit: the pinned-output check, the integral action)"""
    u_max: float = 7.5
    """highest voltage the controller outputs [V]"""
    pin_error: float = 2e-6
    """pinned-output check: error margin [m] (the error asks for the other direction by more, or |e| has
    grown by more since the pinned stretch began)"""
    pin_time: float = 2e-3
    """time at a voltage limit in a row after which a bad error trips [s] (0 = check off)"""
    action: str = "ramp"
    """safe action after a trip: "ramp" (to u_rest at ramp_rate), "hold" (the last voltage) or "integral" (a
    conservative, integral-only loop to safe_position at gain safe_gain, its steps at most ramp_rate)"""
    u_rest: float = 0.0
    """rest voltage of the ramp [V]"""
    ramp_rate: float = 750.0
    """ramp rate [V/s]"""
    safe_position: float = 40e-6
    """setpoint of the integral action [m]"""
    safe_gain: float = 3e6
    """gain of the integral action [V/(m s)]"""

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"Supervisor.enabled must be True or False, got {self.enabled!r}")
        for name in ("error_bound", "activity_bound", "watch_bound", "pin_error", "safe_gain"):
            object.__setattr__(self, name, real(name, getattr(self, name), nonnegative=True))
        for name in ("error_time", "range_time", "activity_time", "watch_time", "pin_time"):
            object.__setattr__(self, name, _time(name, getattr(self, name)))
        lo, hi = real("y_min", self.y_min), real("y_max", self.y_max)
        if hi <= lo:
            raise ParameterError(f"Supervisor: y_max must be > y_min, got y_min={lo!r}, y_max={hi!r} m")
        object.__setattr__(self, "y_min", lo)
        object.__setattr__(self, "y_max", hi)
        ulo, uhi = real("u_min", self.u_min), real("u_max", self.u_max)
        if uhi <= ulo:
            raise ParameterError(f"Supervisor: u_max must be > u_min, got u_min={ulo!r}, u_max={uhi!r} V")
        object.__setattr__(self, "u_min", ulo)
        object.__setattr__(self, "u_max", uhi)
        object.__setattr__(self, "safe_position", real("safe_position", self.safe_position))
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
        # at a limit: within 1e-9 of the voltage range of it (the controllers clip to it exactly)
        tol = 1e-9 * (self.u_max - self.u_min)
        q[_UMINS], q[_UMAXS] = self.u_min, self.u_max
        q[_ULO], q[_UHI], q[_NP], q[_EPIN] = self.u_min + tol, self.u_max - tol, samples(self.pin_time), self.pin_error
        q[_ACTION] = ACTIONS.index(self.action)
        q[_UREST] = self.u_rest
        q[_RATE] = self.ramp_rate / fs
        q[_KIS], q[_RSAFE] = self.safe_gain / fs, self.safe_position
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
        d = dataclass_kwargs(cls, d, "supervisor")
        return cls(**d)


def default_supervisor(gains, params, layout, **changes) -> Supervisor:
    """the default supervisor of a gain set whose packed parameters are ``params`` (``layout``): off
    when the layout names no voltage range (UMIN, UMAX)"""
    from ..models.statics import reachable_band
    from .serialization import _nominal_model

    if not ("UMIN" in layout.index and "UMAX" in layout.index):
        return Supervisor(enabled=False, **changes)
    u_lo, u_hi = float(params[layout["UMIN"]]), float(params[layout["UMAX"]])
    d = dict(activity_bound=0.05 * (u_hi - u_lo), u_rest=u_lo, ramp_rate=(u_hi - u_lo) / 10e-3, u_min=u_lo,
             u_max=u_hi)
    model = _nominal_model(gains) if dataclasses.is_dataclass(gains) else None
    if model is not None:
        lo, hi = reachable_band(model)
        span = hi - lo
        d.update(y_min=min(0.0, lo) - 0.25 * span, y_max=hi + 0.25 * span, error_bound=0.5 * span,
                 pin_error=span / 8.0, safe_position=0.5 * (lo + hi),
                 safe_gain=2.0 * math.pi * SAFE_CROSSOVER * (u_hi - u_lo) / span)
    else:
        d.update(error_time=0.0, range_time=0.0, pin_time=0.0)
    d.update(changes)
    return Supervisor(**d)


def status_of(w) -> tuple[int, int]:
    """(cause code, sample of the trip or -1) of a supervisor state vector"""
    return int(w[_STATUS]), int(w[_KTRIP])
