"""Controllers as discrete linear systems about an operating point (issue 13, item 2).

:func:`linearize_controller` linearises the controller's own compiled kernel, the function that
``step()``, the simulator and the C export run, so that the linear model can never drift from the
controller it describes. For any kernel ``u_k = g(s_k, r_k, y_k)``, ``s_{k+1} = f(s_k, r_k, y_k)``:

1. **operating point**: the kernel is run to its equilibrium at the reference r0 = y0, in closed
   loop with the affine linearised plant ``y = y0 + P (u - u0)`` when a :class:`LinearPlant` is
   given (so that integral states hold the equilibrium voltage u0 of the plant), otherwise with
   y = r0 held;
2. **step sizes**: a pilot run from the equilibrium with 1 nm random perturbations of y and r
   measures the natural small-signal scale of every state; states that do not move are not
   reachable from the inputs (sample counter, flags) and are dropped;
3. **Jacobian** of (f, g) by central differences at those scales and at half and a quarter of
   them, extrapolated (Richardson) pairwise, and one-sided differences at the smallest step: a
   kernel that is differentiable there (PID, SMC, AISMC inside the boundary layer with its
   hysteresis estimates at zero, HGO, notch; products such as |v| z whose factors both move are
   o(h) and extrapolate away) gives the same estimates to rounding, and the model is marked
   ``exact``. A kernel with a kink there (|v| z0 with z0 != 0: the dual observer and the
   hysteresis compensation of an AISMC whose estimates absorbed a model mismatch) has different
   one-sided slopes: the model is their mean, the response to a small symmetric signal (the
   describing function), and it is marked approximate with the relative size of the kink; a kernel
   that is not differentiable at all (Levant's differentiator, the sign law) gives step-dependent
   slopes and is marked approximate too;
4. **reduction**: states that the inputs cannot reach or that never reach u through the Jacobian's
   nonzero pattern are removed (e.g. an adaptive gain whose effect on u vanishes inside the
   layer, stored monitor values).

Central differences take the mean slope of a kink, which is the symmetric small-signal
convention of :func:`~piezostage.analysis.linearize.linearize` (|v| terms of the friction model
and of the dual observer contribute nothing at rest).

Sign convention: the model's inputs are (r [m], y [m]), its output u [V]; the feedback part
K(z) = -du/dy, so that the loop gain is L = K P and S = 1 / (1 + L).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validation import integer, real
from ..errors import ParameterError
from .linearize import LinearPlant, freeze_arrays, ss_frequency_response, zoh_discretize

__all__ = ["LinearController", "linearize_controller"]

#: amplitude of the pilot perturbation of y and r [m]
PILOT_AMPLITUDE = 1e-9
#: relative disagreement of the Jacobian at two step sizes below which the model is exact
EXACT_TOL = 1e-6
#: relative difference of the one-sided slopes (at a quarter of the natural scale) below which there is no kink
KINK_TOL = 1e-5


@dataclass(frozen=True)
class LinearController:
    """A controller linearised about an operating point: discrete state space (r, y) -> u.

    ``A`` (n, n), ``B`` (n, 2) with columns (r [m], y [m]), ``C`` (1, n), ``D`` (1, 2), sample
    period ``dt`` [s]; ``state_names`` name the kernel states kept (monitor names where the kernel
    declares them, else ``s[i]``). ``exact`` is False when the kernel is not differentiable at the
    operating point (then ``disagreement`` is the relative change of the Jacobian between two
    step sizes). ``operating_point``: y0 [m], u0 [V], how it was reached.

    ``kind``: the controller family; ``note``: how the linearisation was obtained.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    state_names: tuple
    kind: str = "controller"
    exact: bool = True
    disagreement: float = 0.0
    operating_point: dict = field(default_factory=dict)
    note: str = ""

    def __post_init__(self):
        freeze_arrays(self, ("A", "B", "C", "D"))

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def statespace(self):
        """the discrete ``control.StateSpace`` with inputs ``r_m``, ``y_m`` and output ``u_V``"""
        import control as ct

        return ct.ss(self.A, self.B, self.C, self.D, self.dt, inputs=["r_m", "y_m"], outputs=["u_V"],
                     name=self.kind)

    def feedback(self):
        """the feedback part K(z) = -u/y as a discrete ``control.StateSpace`` (input ``y_m``,
        output ``u_V`` with the sign reversed, so the loop gain is K P)"""
        import control as ct

        return ct.ss(self.A, self.B[:, 1:2], -self.C, -self.D[:, 1:2], self.dt, inputs=["y_m"], outputs=["-u_V"],
                     name=f"{self.kind}-feedback")

    def frequency_response(self, f_hz) -> np.ndarray:
        """K(e^{j 2 pi f dt}) = -u/y at ``f_hz`` [Hz], [V/m]"""
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float).ravel() * self.dt)
        return -ss_frequency_response(self.A, self.B[:, 1:2], self.C, self.D[:, 1:2], z)

    def reference_response(self, f_hz) -> np.ndarray:
        """u/r at ``f_hz`` [Hz] with y held, [V/m]"""
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float).ravel() * self.dt)
        return ss_frequency_response(self.A, self.B[:, :1], self.C, self.D[:, :1], z)

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A) if self.A.size else np.zeros(0, dtype=complex)


# ------------------------------------------------------------------------------------------------
def _call(step, p, s, y, r):
    return float(step(p, s, float(y), float(r), math.nan, math.nan))


class _AffinePlant:
    """y_k = y0 + P (u - u0): the sampled linear plant around its equilibrium"""

    def __init__(self, plant: LinearPlant, fs: float, y0: float):
        self.Ad, self.Bd, self.Cd, self.Dd = zoh_discretize(plant.A, plant.B, plant.C, plant.D, 1.0 / fs, plant.delay)
        self.b = np.ascontiguousarray(self.Bd[:, 0])
        self.c = np.ascontiguousarray(self.Cd[0])
        self.x = np.zeros(self.Ad.shape[0])
        self.y0 = y0
        self.u0 = float(plant.operating_point.get("u0_V", plant.operating_point.get("u0", 0.0)))

    def output(self) -> float:
        return self.y0 + float(self.c @ self.x)       # strictly proper: Dd = 0 for the stage models

    def advance(self, u: float) -> None:
        self.x = self.Ad @ self.x + self.b * (u - self.u0)


def _settle(step, p, s, y0, plant, fs, n_steps):
    """run the kernel to its equilibrium; returns (how, u at the end). With a plant, the loop
    stops early once y is back at y0 to 1e-13 m and u has not moved by 1e-12 V for 200 periods."""
    if plant is not None:
        ap = _AffinePlant(plant, fs, y0)
        u = math.nan
        y = ap.output()
        quiet = 0
        u_tail = []
        tail = max(10, n_steps // 10)
        for i in range(n_steps):
            u_prev = u
            u = _call(step, p, s, y, y0)
            ap.advance(u)
            y = ap.output()
            if not (math.isfinite(u) and math.isfinite(y) and abs(y - y0) < 1e-3):
                return "diverged", u
            quiet = quiet + 1 if (abs(y - y0) < 1e-13 and abs(u - u_prev) < 1e-12) else 0
            if quiet >= 200:
                return "closed loop with the linearised plant", u
            if i >= n_steps - tail:
                u_tail.append(u)
        # the loop must have come to rest: y back at y0 within 1e-6 of the perturbation scale
        if abs(y - y0) > 1e-9:
            if max(u_tail) - min(u_tail) < 1e-12 * max(1.0, abs(u)):
                raise ParameterError(f"the controller's output stays at {u:.6g} V while the loop is away from y0 = "
                                     f"{y0 * 1e6:.4g} um (the plant needs {ap.u0:.6g} V there): it saturates; the "
                                     "operating point is outside its output range")
            return "not settled", u
        return "closed loop with the linearised plant", u
    u = math.nan
    for _ in range(n_steps):
        u = _call(step, p, s, y0, y0)
    return "controller alone, y = r = y0 held", u


def _jacobian(step, p, s0, y0, h_s, h_in, cols):
    """central, forward and backward differences of d(s_next, u)/d(s_j, r, y); ``cols`` the state indices"""
    n = s0.size

    def ev(ds_idx, dv, dr, dy):
        s = s0.copy()
        if ds_idx is not None:
            s[ds_idx] += dv
        u = _call(step, p, s, y0 + dy, y0 + dr)
        return np.concatenate([s, [u]])

    F0 = ev(None, 0, 0, 0)
    cols_out = []
    for j in cols:
        cols_out.append((ev(j, h_s[j], 0, 0), ev(j, -h_s[j], 0, 0), h_s[j]))
    cols_out.append((ev(None, 0, h_in, 0), ev(None, 0, -h_in, 0), h_in))
    cols_out.append((ev(None, 0, 0, h_in), ev(None, 0, 0, -h_in), h_in))
    Jc = np.stack([(a - b) / (2 * h) for a, b, h in cols_out], axis=1)
    Jf = np.stack([(a - F0) / h for a, _, h in cols_out], axis=1)
    Jb = np.stack([(F0 - b) / h for _, b, h in cols_out], axis=1)
    assert Jc.shape == (n + 1, len(cols) + 2)
    return Jc, Jf, Jb


def _reduce(A, B, C, D):
    """indices of the states reachable from the inputs and observable at the output (nonzero pattern)"""
    n = A.shape[0]
    reach = set(np.flatnonzero(np.any(B != 0, axis=1)).tolist())
    frontier = list(reach)
    while frontier:
        j = frontier.pop()
        for i in np.flatnonzero(A[:, j] != 0):
            if int(i) not in reach:
                reach.add(int(i))
                frontier.append(int(i))
    obs = set(np.flatnonzero(C[0] != 0).tolist())
    frontier = list(obs)
    while frontier:
        i = frontier.pop()
        for j in np.flatnonzero(A[i, :] != 0):
            if int(j) not in obs:
                obs.add(int(j))
                frontier.append(int(j))
    return sorted(reach & obs) if n else []


def linearize_controller(controller, plant: LinearPlant | None = None, *, y0: float | None = None,
                         settle_steps: int = 4000) -> LinearController:
    """Linearise a controller's kernel about the equilibrium at the position ``y0`` [m].

    Parameters
    ----------
    controller : KernelController
        any piezostage controller (PID, SMC, SMCPI, AISMC or a custom kernel controller).
    plant : LinearPlant or None
        the linearised plant (see :func:`~piezostage.analysis.linearize`); with it, the operating
        point is the closed-loop equilibrium at r = y0 (integral states hold the plant's
        equilibrium voltage). Without it, the controller runs alone with y = r = y0.
    y0 : float or None
        operating position [m] (default: the plant's operating point x0, else 20 um).
    settle_steps : int
        control periods run to reach the equilibrium.
    """
    from ..controllers.base import KernelController

    if not isinstance(controller, KernelController):
        raise ParameterError(f"controller must be a piezostage controller (KernelController), got {type(controller).__name__}")
    if plant is not None and not isinstance(plant, LinearPlant):
        raise ParameterError(f"plant must be a LinearPlant (piezostage.analysis.linearize) or None, got {type(plant).__name__}")
    if y0 is None:
        y0 = float(plant.operating_point.get("x0_m", 20e-6)) if plant is not None else 20e-6
        if plant is not None and y0 == 0.0:
            y0 = 20e-6
    y0 = real("y0", y0)
    settle_steps = integer("settle_steps", settle_steps, low=10, high=10_000_000)
    # a controller whose slow online estimates act only to second order about an equilibrium (the
    # AISMC's stiffness estimate: its gradient is a product of two deviations) linearises with them frozen
    frozen = getattr(controller, "frozen_for_linearization", None)
    if callable(frozen):
        controller = frozen()
    dt = controller.dt
    fs = 1.0 / dt
    bundle = controller.kernel
    step = bundle.step
    p = np.array(bundle.params)
    s = np.array(bundle.state0)
    how, u_op = _settle(step, p, s, y0, plant, fs, settle_steps)
    if how in ("diverged", "not settled"):
        # an unstable (or very slow) loop has no equilibrium to linearise about: the controller alone
        s = np.array(bundle.state0)
        how2, u_op = _settle(step, p, s, y0, None, fs, settle_steps)
        how = f"the closed loop {how}; {how2}"
    s_op = s.copy()
    n = s_op.size

    # pilot: natural scale of each state under 1 nm perturbations of y and r
    rng = np.random.default_rng(12345)
    m = 64
    dy = PILOT_AMPLITUDE * rng.standard_normal(m)
    dr = PILOT_AMPLITUDE * rng.standard_normal(m)
    s_a = s_op.copy()
    s_b = s_op.copy()
    S_a = np.empty((m, n))
    S_b = np.empty((m, n))
    for k in range(m):
        _call(step, p, s_a, y0, y0)
        _call(step, p, s_b, y0 + dy[k], y0 + dr[k])
        S_a[k] = s_a
        S_b[k] = s_b
    scale = np.sqrt(np.mean((S_b - S_a) ** 2, axis=0))
    moving = np.flatnonzero(scale > 0)
    h = np.where(scale > 0, scale, 1.0)

    # central differences at h, h/2, h/4, each pair extrapolated (Richardson) against the O(h) error of
    # second-order terms with a kink (|v| z with both proportional to the step); a differentiable
    # kernel gives the same two extrapolations to rounding
    Jh = [_jacobian(step, p, s_op, y0, f * h, f * PILOT_AMPLITUDE, moving) for f in (1.0, 0.5, 0.25)]
    J2 = 2.0 * Jh[1][0] - Jh[0][0]
    J1 = 2.0 * Jh[2][0] - Jh[1][0]
    A_full = J1[moving][:, : moving.size]
    B_full = J1[moving][:, moving.size:]
    C_full = J1[n:, : moving.size]
    D_full = J1[n:, moving.size:]
    # relative disagreement, per output row, against the row's magnitude at the natural scales: of
    # the two extrapolations (a slope that depends on the step), and of the one-sided slopes at the
    # smallest step (a kink: |v| z0 with z0 != 0 at the operating point has slopes +-z0 either side,
    # whose central difference is their mean)
    sc = np.concatenate([h[moving], [PILOT_AMPLITUDE, PILOT_AMPLITUDE]])
    rows = np.concatenate([moving, [n]])

    def rel(Ja, Jb_):
        Wa, Wb = Ja[rows] * sc, Jb_[rows] * sc
        mag = np.max(np.abs(J1[rows] * sc), axis=1, keepdims=True)
        mag[mag == 0] = 1.0
        return float(np.max(np.abs(Wa - Wb) / mag)) if Wa.size else 0.0

    dis = rel(J1, J2)
    kink = rel(Jh[2][1], Jh[2][2])
    keep = _reduce(A_full, B_full, C_full, D_full)
    A = A_full[np.ix_(keep, keep)]
    B = B_full[keep]
    C = C_full[:, keep]
    D = D_full
    if not np.any(C) and not np.any(D[:, 1]):
        raise ParameterError(f"the {getattr(controller, 'kind', 'controller')} output does not respond to y at the "
                             f"operating point y0 = {y0 * 1e6:.4g} um (u = {u_op:.4g} V): saturated, or no feedback")
    names = {v: k for k, v in bundle.monitors.items()}
    state_names = tuple(names.get(int(moving[i]), f"s[{int(moving[i])}]") for i in keep)
    exact = dis <= EXACT_TOL and kink <= KINK_TOL
    if exact:
        note = "exact: the kernel is differentiable about the operating point"
    elif dis > EXACT_TOL:
        note = (f"approximate: the kernel's slope depends on the step (by {dis:.2g}): not differentiable at the "
                "operating point; the model is the mean slope")
    else:
        note = (f"approximate: the kernel has a kink at the operating point (one-sided slopes differ by up to "
                f"{100 * kink:.3g} % of the largest entry of their row); the model is the mean slope, the response to "
                "a small symmetric signal (describing function)")
    op = {"y0_m": y0, "u0_V": u_op, "reached": how}
    return LinearController(A=A, B=B, C=C, D=D, dt=dt, state_names=state_names,
                            kind=getattr(controller, "kind", "controller"), exact=exact, disagreement=max(dis, kink),
                            operating_point=op, note=note)
