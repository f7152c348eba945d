"""Small-signal linearisation of the stage models, and their exact sampled form (issue 13, item 2).

:func:`linearize` turns a :class:`~piezostage.StageParams`, a :class:`~piezostage.Stage` or an
identified model into a :class:`LinearPlant`: the continuous state-space model from the DAC
voltage u [V] to the measured displacement y [m] about an operating point, plus a pure dead time.
``LinearPlant.statespace()`` gives it as a ``control.StateSpace`` (dead time as a Pade
approximation) and ``LinearPlant.to_discrete(fs)`` as the exact sampled plant seen by a digital
loop (zero-order hold, dead time exact, also fractions of a sample).

The small-signal stiffness of the hysteresis (METHOD §1.3 P3): about a rest state with friction
state z0, the incremental stiffness is ``k + Psi'(x0) + beta0 (sigma0 - sigma1 d z0)`` where d is
the direction of motion. ``direction=0`` (default) is the symmetric small-signal value
``k + Psi'(x0) + beta0 sigma0``: a small oscillation traces minor loops whose first-harmonic
stiffness is the mean of the two branches, and it drives z to the centre of the loop (the
z-increments of a cycle sum to -4 a sigma1 z for amplitude a). ``direction=+1`` / ``-1`` is the
branch of a motion in that direction (e.g. ``direction=+1, z0=z_sat`` is the saturated
``k + Psi'(x0)``, ``direction=-1, z0=z_sat`` just after a reversal ``k + Psi'(x0) + 2 beta0
sigma0``); on a moving branch the damping is also reduced by ``beta1 sigma1 d z0``. The state z
is then ``z0 + (sigma0 - sigma1 d z0)(x - x0)`` and is not a state of the linear model.

What a :class:`~piezostage.Stage` adds (METHOD §6.5, the same equations as the simulator's
``models._kernels.plant_deriv``): the amplifier first-order lag (state ua [V]), the second mode
(q [m], qd [m/s], driven by the force over k), the Kelvin-Voigt creep (c1, c2 [m]), the sensor
first-order lag (ys [m]) and the computation/IO delay of ``realism.delay_samples`` samples at
``fs``. Noise, quantisation, saturation, slew-rate limit and cross-coupling are not linear
small-signal dynamics and are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .._validation import choice, integer, real
from ..errors import ParameterError
from ..models.params import StageParams

__all__ = ["LinearPlant", "linearize", "zoh_discretize", "ss_frequency_response"]

#: default Pade order of the continuous form of the dead time
PADE_ORDER = 3


def freeze_arrays(obj, names, dtype=float) -> None:
    """set the named fields of a frozen dataclass to read-only copies (dtype ``dtype``, None: kept)"""
    for name in names:
        a = np.array(getattr(obj, name), dtype=dtype)
        a.setflags(write=False)
        object.__setattr__(obj, name, a)


def ss_frequency_response(A, B, C, D, s) -> np.ndarray:
    """C (s I - A)^-1 B + D of a SISO state-space model at the complex points ``s`` (1-D array)"""
    A = np.asarray(A, dtype=float)
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    C = np.asarray(C, dtype=float).reshape(-1, n)
    D = np.asarray(D, dtype=float).reshape(C.shape[0], B.shape[1])
    if n == 0:
        return np.broadcast_to(D[0, 0], s.shape).astype(complex)
    M = s[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B[:, :1], (s.size, n, 1)).astype(complex))
    return (C[:1] @ X)[:, 0, 0] + D[0, 0]


def zoh_discretize(A, B, C, D, Ts: float, delay: float = 0.0):
    """Exact zero-order-hold discretisation of x' = A x + B u(t - delay), y = C x + D u(t - delay).

    The input is held on [k Ts, (k+1) Ts) and acts ``delay`` [s] later: delay = (n + f) Ts with
    whole samples n and a fraction 0 <= f < 1. Over one period the delayed input is u_{k-n-1} on
    the first f Ts and u_{k-n} on the rest, so (Franklin, Powell & Workman, §4.3.4)::

        x_{k+1} = Phi x_k + Gamma1 u_{k-n-1} + Gamma0 u_{k-n}
        Gamma0  = int_0^{(1-f)Ts} e^{A s} ds B,   Gamma1 = e^{A (1-f) Ts} int_0^{f Ts} e^{A s} ds B

    The past inputs are shift-register states appended after x. Returns (Ad, Bd, Cd, Dd) of the
    sampled system u_k -> y_k.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n_x = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n_x, 1)
    C = np.asarray(C, dtype=float).reshape(1, n_x)
    D = float(np.asarray(D, dtype=float).reshape(-1)[0]) if np.size(D) else 0.0
    Ts = real("Ts", Ts, positive=True)
    delay = real("delay", delay, nonnegative=True)
    q = delay / Ts
    n_d = int(math.floor(q + 1e-9))
    f = q - n_d
    if f < 1e-9:
        f = 0.0

    def integral(h):
        """(e^{A h}, int_0^h e^{A s} ds B) from one block matrix exponential"""
        M = np.zeros((n_x + 1, n_x + 1))
        M[:n_x, :n_x] = A * h
        M[:n_x, n_x:] = B * h
        E = scipy.linalg.expm(M)
        return E[:n_x, :n_x], E[:n_x, n_x:]

    Phi, _ = integral(Ts)
    E0, G0 = integral((1.0 - f) * Ts)
    G1 = E0 @ integral(f * Ts)[1] if f > 0 else np.zeros((n_x, 1))
    # input taps: u_{k-n} with Gamma0, u_{k-n-1} with Gamma1; D acts on u(kTs - delay)
    taps = {n_d: G0}
    if f > 0:
        taps[n_d + 1] = taps.get(n_d + 1, 0) + G1
    d_tap = n_d + 1 if f > 0 else n_d
    m = max(list(taps) + [d_tap])            # shift-register length: u_{k-1} .. u_{k-m}
    N = n_x + m
    Ad = np.zeros((N, N))
    Bd = np.zeros((N, 1))
    Cd = np.zeros((1, N))
    Dd = np.zeros((1, 1))
    Ad[:n_x, :n_x] = Phi
    Cd[0, :n_x] = C[0]
    for lag, G in taps.items():
        if lag == 0:
            Bd[:n_x] += G
        else:
            Ad[:n_x, n_x + lag - 1:n_x + lag] += G
    if d_tap == 0:
        Dd[0, 0] = D
    else:
        Cd[0, n_x + d_tap - 1] += D
    if m > 0:
        Bd[n_x, 0] = 1.0                       # w1_{k+1} = u_k
        for i in range(1, m):
            Ad[n_x + i, n_x + i - 1] = 1.0     # w_{i+1, k+1} = w_{i, k}
    return Ad, Bd, Cd, Dd


@dataclass(frozen=True)
class LinearPlant:
    """A linearised plant: continuous delay-free state space u [V] -> y [m] plus a dead time.

    ``A`` (n, n), ``B`` (n, 1), ``C`` (1, n), ``D`` (1, 1) in SI units, with the states named in
    ``state_names``; ``delay`` [s] is the whole input-output dead time (computation/IO delay and
    identified dead time). Use :meth:`statespace` for python-control's continuous model,
    :meth:`to_discrete` for the sampled plant of a digital loop and :meth:`frequency_response`
    for the exact continuous response (delay included).

    ``input_unit``, ``output_unit``: "V" (or "N") and "m".
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_names: tuple
    delay: float = 0.0
    """input-output dead time [s]"""
    stiffness: float = 0.0
    """small-signal stiffness of the mechanics at the operating point [N/m]"""
    damping: float = 0.0
    """small-signal damping of the mechanics at the operating point [N*s/m]"""
    mass: float = 0.0
    """moving mass [kg]"""
    operating_point: dict = field(default_factory=dict)
    """x0 [m], z0 [m], direction, the equilibrium voltage u0 [V], and what was linearised"""
    input_unit: str = "V"
    output_unit: str = "m"

    def __post_init__(self):
        freeze_arrays(self, ("A", "B", "C", "D"))
        n = self.A.shape[0]
        if self.A.shape != (n, n) or self.B.shape != (n, 1) or self.C.shape != (1, n) or self.D.shape != (1, 1):
            raise ParameterError(f"LinearPlant needs A (n, n), B (n, 1), C (1, n), D (1, 1); got {self.A.shape}, "
                                 f"{self.B.shape}, {self.C.shape}, {self.D.shape}")
        if len(self.state_names) != n:
            raise ParameterError(f"LinearPlant has {n} states but {len(self.state_names)} state names")
        object.__setattr__(self, "delay", real("delay", self.delay, nonnegative=True))

    # -- python-control --------------------------------------------------------------------------
    def statespace(self, *, pade_order: int = PADE_ORDER):
        """the continuous ``control.StateSpace`` (input ``u_V``, output ``y_m``) with the dead time
        as a Pade approximation of ``pade_order`` (0 = dead time left out; then see :attr:`delay`)"""
        import control as ct

        order = integer("pade_order", pade_order, low=0, high=20)
        G = ct.ss(self.A, self.B, self.C, self.D)
        if self.delay > 0 and order > 0:
            num, den = ct.pade(self.delay, order)
            G = ct.series(ct.ss(ct.tf(num, den)), G)
        return ct.ss(G.A, G.B, G.C, G.D, inputs=["u_V"], outputs=["y_m"], name="plant")

    def to_discrete(self, fs: float):
        """the sampled plant u_k [V] -> y_k [m] at ``fs`` [Hz] as a discrete ``control.StateSpace``:
        zero-order hold and the dead time exact (:func:`zoh_discretize`)"""
        import control as ct

        fs = real("fs", fs, positive=True)
        Ad, Bd, Cd, Dd = zoh_discretize(self.A, self.B, self.C, self.D, 1.0 / fs, self.delay)
        return ct.ss(Ad, Bd, Cd, Dd, 1.0 / fs, inputs=["u_V"], outputs=["y_m"], name="plant")

    def discrete_response(self, f_hz, fs: float) -> np.ndarray:
        """frequency response of the sampled plant (:meth:`to_discrete`) at ``f_hz`` [Hz], [m/V]

        ``fs``: the sampling rate [Hz].
        """
        fs = real("fs", fs, positive=True)
        Ad, Bd, Cd, Dd = zoh_discretize(self.A, self.B, self.C, self.D, 1.0 / fs, self.delay)
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) / fs)
        return ss_frequency_response(Ad, Bd, Cd, Dd, z)

    # -- direct evaluation -----------------------------------------------------------------------
    def frequency_response(self, f_hz) -> np.ndarray:
        """exact continuous response y/u at ``f_hz`` [Hz] (dead time included), [m/V]"""
        f = np.asarray(f_hz, dtype=float)
        s = 2j * np.pi * f.ravel()
        h = ss_frequency_response(self.A, self.B, self.C, self.D, s) * np.exp(-s * self.delay)
        return h.reshape(f.shape)

    def poles(self) -> np.ndarray:
        """poles of the delay-free continuous model [rad/s]"""
        return np.linalg.eigvals(self.A) if self.A.size else np.zeros(0, dtype=complex)

    @property
    def dc_gain(self) -> float:
        """static gain y/u [m/V]"""
        return float(np.real(ss_frequency_response(self.A, self.B, self.C, self.D, np.array([0.0]))[0]))

    def modes(self) -> list[dict]:
        """the complex pole pairs as modes: f_n [Hz], zeta [-], in increasing frequency"""
        out = []
        for p in self.poles():
            if p.imag > 0:
                wn = abs(p)
                out.append({"f_hz": wn / (2 * math.pi), "zeta": -p.real / wn})
        return sorted(out, key=lambda m: m["f_hz"])


# ------------------------------------------------------------------------------------------------
def _mechanics(p: StageParams, x0: float, z0: float, direction: float) -> tuple[float, float, float]:
    """(small-signal stiffness [N/m], damping [N*s/m], equilibrium voltage [V]) of Eq. (6)"""
    p1, p3, p5 = p.psi
    dpsi = p1 + 3 * p3 * x0 ** 2 + 5 * p5 * x0 ** 4
    kz = p.sigma0 - p.sigma1 * direction * z0        # dz/dx on the branch (direction 0: mean of both)
    stiff = p.k + dpsi + p.beta0 * kz
    damp = p.c - p.beta1 * p.sigma1 * direction * z0
    u0 = (p.k * x0 + float(p.Psi(x0)) + p.beta0 * z0) / p.g_u
    return stiff, damp, u0


class _Builder:
    """assembles a cascade of first- and second-order blocks into one (A, B, C, D)"""

    def __init__(self):
        self.names: list[str] = []
        self.rows: list[dict] = []      # per state: {source: coefficient} incl. "u"

    def add(self, name: str) -> int:
        self.names.append(name)
        self.rows.append({})
        return len(self.names) - 1

    def matrices(self, output: dict):
        n = len(self.names)
        A = np.zeros((n, n))
        B = np.zeros((n, 1))
        for i, row in enumerate(self.rows):
            for src, v in row.items():
                if src == "u":
                    B[i, 0] += v
                else:
                    A[i, src] += v
        C = np.zeros((1, n))
        for src, v in output.items():
            C[0, src] += v
        return A, B, C, np.zeros((1, 1))


def _check_operating_point(p: StageParams, x0, z0, direction):
    x0 = real("x0", x0)
    z0 = real("z0", z0)
    if direction not in (-1, 0, 1):
        raise ParameterError(f"direction must be -1, 0 or +1 (motion down, symmetric small signal, up), got {direction!r}")
    if p.sigma1 > 0 and abs(z0) > p.z_sat * (1 + 1e-9):
        raise ParameterError(f"z0 must lie within +-sigma0/sigma1 = +-{p.z_sat:.6g} m (METHOD §1.3 P1), got {z0:.6g} m")
    return x0, z0, float(direction)


def _linearize_params(p: StageParams, *, x0, z0, direction, realism=None, fs=None, delay=0.0, source="params",
                      true=False, mode2=True):
    x0, z0, direction = _check_operating_point(p, x0, z0, direction)
    stiff, damp, u0 = _mechanics(p, x0, z0, direction)
    if not stiff > 0:
        raise ParameterError(f"the small-signal stiffness at this operating point is {stiff:.6g} N/m, not > 0")
    b = _Builder()
    ix = b.add("x_m")
    iv = b.add("v_m_per_s")
    force_src = {"u": p.g_u}           # F = g_u * (amplifier output or u)
    r = realism
    if r is not None and r.amp_bandwidth > 0:
        wa = 2 * math.pi * r.amp_bandwidth
        ia = b.add("ua_V")
        b.rows[ia] = {ia: -wa, "u": wa}
        force_src = {ia: p.g_u}
    b.rows[ix] = {iv: 1.0}
    b.rows[iv] = {ix: -stiff / p.m, iv: -damp / p.m, **{k: v / p.m for k, v in force_src.items()}}
    sensed = {ix: 1.0}
    if r is not None and mode2 and r.mode2_kappa > 0:
        w2 = 2 * math.pi * r.mode2_freq
        iq = b.add("q_m")
        iqd = b.add("qd_m_per_s")
        b.rows[iq] = {iqd: 1.0}
        b.rows[iqd] = {iq: -w2 * w2, iqd: -2 * r.mode2_zeta * w2,
                       **{k: r.mode2_kappa * w2 * w2 * v / p.k for k, v in force_src.items()}}
        sensed[iq] = 1.0
    if r is not None and r.creep_amplitude > 0:
        for j, tau in enumerate(r.creep_tau, start=1):
            ic = b.add(f"c{j}_m")
            a = 0.5 * r.creep_amplitude
            b.rows[ic] = {ic: -1.0 / tau, **{k: a * v / (p.k * tau) for k, v in force_src.items()}}
            sensed[ic] = 1.0
    if r is not None and r.sensor_bandwidth > 0:
        ws = 2 * math.pi * r.sensor_bandwidth
        iy = b.add("ys_m")
        b.rows[iy] = {iy: -ws, **{k: ws * v for k, v in sensed.items()}}
        out = {iy: 1.0}
    else:
        out = sensed
    A, B, C, D = b.matrices(out)
    op = {"x0_m": x0, "z0_m": z0, "direction": direction, "u0_V": u0, "source": source, "true_parameters": bool(true)}
    if fs is not None:
        op["fs_hz"] = fs
    return LinearPlant(A=A, B=B, C=C, D=D, state_names=tuple(b.names), delay=delay, stiffness=stiff, damping=damp,
                       mass=p.m, operating_point=op)


def _linearize_bouc_wen(model, *, x0, z0, direction, delay):
    """Bouc-Wen oscillator m y'' + c y' + k y + z = g u about a rest state: dz/dy on the branch
    alpha - beta (gamma d |z0|^(nu-1) z0 + delta d... ); direction 0 is the mean of both branches"""
    p = model.params
    x0 = real("x0", x0)
    z0 = real("z0", z0)
    if direction not in (-1, 0, 1):
        raise ParameterError(f"direction must be -1, 0 or +1, got {direction!r}")
    az = abs(z0)
    # dz/dy = alpha - beta (gamma sign(dy) |z|^(nu-1) z + delta |z|^nu) on a branch of sign(dy) = d;
    # the mean of the two branches drops the gamma term
    kz = p.alpha - p.beta * (p.gamma * direction * az ** (p.nu - 1) * z0 + p.delta * az ** p.nu)
    stiff = p.k_L + kz
    if not stiff > 0:
        raise ParameterError(f"the small-signal stiffness at this operating point is {stiff:.6g} N/m, not > 0")
    g = model.input_gain
    A = np.array([[0.0, 1.0], [-stiff / p.m_L, -p.c_L / p.m_L]])
    B = np.array([[0.0], [g / p.m_L]])
    C = np.array([[1.0, 0.0]])
    op = {"x0_m": x0, "z0_N": z0, "direction": float(direction), "u0": (p.k_L * x0 + z0) / g, "source": "identified"}
    return LinearPlant(A=A, B=B, C=C, D=np.zeros((1, 1)), state_names=("x_m", "v_m_per_s"), delay=delay,
                       stiffness=stiff, damping=p.c_L, mass=p.m_L, operating_point=op,
                       input_unit=getattr(model, "input_unit", "V"))


def linearize(model, *, axis: str = "x", x0: float = 0.0, z0: float = 0.0, direction: int = 0,
              fs: float | None = None, true: bool = False, delay_samples: int | None = None) -> LinearPlant:
    """Linearise ``model`` about a rest state; returns a :class:`LinearPlant` (u [V] -> y [m]).

    Parameters
    ----------
    model : StageParams, Stage or identified model
        a bare :class:`~piezostage.StageParams` gives the mechanics of Eq. (6) alone; a
        :class:`~piezostage.Stage` adds its realism items (amplifier, second mode, creep, sensor,
        computation delay); an identified model (``hfm``/``linear``: ``.params`` a StageParams;
        ``bouc-wen``) adds its identified ``dead_time``. A quasi-static model has no dynamics to
        linearise and is refused.
    axis : str
        axis of a Stage.
    x0 : float
        operating displacement of the platform [m] (enters through Psi'(x0)).
    z0 : float
        friction state at the operating point [m] (Bouc-Wen: z [N]); 0 = virgin / centred minor loop.
    direction : {-1, 0, +1}
        branch of the hysteresis: 0 = symmetric small signal (see the module docstring).
    fs : float or None
        control rate [Hz] that converts a Stage's ``delay_samples`` (default 20 kHz) and the
        ``delay_samples`` given here into seconds (identified models: default the record's rate).
    true : bool
        Stage only: linearise the simulated plant (nominal parameters with the mismatch applied,
        the payload's mass added) instead of the nominal parameters a designer knows. Out of the
        linearisation: a contact (the free stage is linearised) and input-side play operators.
    delay_samples : int or None
        whole samples of computation/IO delay in front of the plant; default: a Stage's
        ``realism.delay_samples``, 0 for StageParams and identified models (the record's own
        input-output relation; a digital loop adds its computation delay, see ``loop_analysis``).
    """
    from ..models.twin import AXES, Stage

    if delay_samples is not None:
        delay_samples = integer("delay_samples", delay_samples, low=0, high=100)
    if not isinstance(true, bool):
        raise ParameterError(f"true must be True or False, got {true!r}")
    if isinstance(model, Stage):
        choice("axis", axis, AXES)
        fs = 20e3 if fs is None else real("fs", fs, positive=True)
        p = model.true_params(axis) if true else model.nominal_params(axis)
        if true and model.realism.payload_mass > 0:  # the simulated plant carries the payload
            p = p.replace(m=p.m + model.realism.payload_mass)
        n = model.realism.delay_samples if delay_samples is None else delay_samples
        return _linearize_params(p, x0=x0, z0=z0, direction=direction, realism=model.realism, fs=fs, delay=n / fs,
                                 source=f"stage {model.name!r} axis {axis}" + (" (true plant)" if true else " (nominal)"),
                                 true=true)
    if true:
        raise ParameterError("true=True needs a Stage (the twin's simulated plant); got "
                             f"{type(model).__name__}")
    if isinstance(model, StageParams):
        n = delay_samples or 0
        if n and fs is None:
            raise ParameterError("delay_samples needs fs (the control rate) for a StageParams model")
        fs = None if fs is None else real("fs", fs, positive=True)
        return _linearize_params(model, x0=x0, z0=z0, direction=direction, fs=fs, delay=n / fs if n else 0.0)
    family = getattr(model, "family", None)
    if family is None or not hasattr(model, "params"):
        raise ParameterError("model must be a StageParams, a Stage or an identified model, got "
                             f"{type(model).__name__}")
    if getattr(model, "dynamics", "full") != "full":
        raise ParameterError(f"the identified {family} model is quasi-static (rate-independent): it has no dynamics "
                             "to linearise; identify a full-dynamics model (--dynamics full)")
    fs = 1.0 / model.dt if fs is None else real("fs", fs, positive=True)
    n = delay_samples or 0
    delay = real("model.dead_time", model.dead_time, nonnegative=True) + n / fs
    if isinstance(model.params, StageParams):
        lp = _linearize_params(model.params, x0=x0, z0=z0, direction=direction, fs=fs, delay=delay,
                               source=f"identified {family} model")
        return lp
    if family == "bouc-wen":
        return _linearize_bouc_wen(model, x0=x0, z0=z0, direction=direction, delay=delay)
    raise ParameterError(f"cannot linearise an identified {family!r} model")
