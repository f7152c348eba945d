"""Repetitive control: a periodic internal model before any controller, for references of known period.

A reference that repeats with a known period T (the multi-frequency signal, a raster line, a sine) leaves
a tracking error that repeats too. The repetitive stage learns it *online*, period after period, and
modifies the reference the controller receives (reference modification: it works around any family,
AISMC, PID, SMC, or a closed servo), in the same compiled kernel :func:`repeat` that runs in
:meth:`~piezostage.controllers.base.KernelController.step`, in the fused simulation loops and in the
exported C (translated from this source by ``controllers._translate``, bit-identical).

With N = T fs samples per period, the error e_k = r_s,k - y_k of the reading y [m] against the target
r_s [m] of the reading (the reference r through the known first-order sensor lag, when
``sensor_bandwidth`` is given, so that the *true* displacement follows r), the learning gain k_r, a
lead of L samples and the zero-phase FIR low-pass Q (taps q_-M .. q_M):

    v_j = c_j + k_r e_{j+L}                  (the correction of phase j, updated with the error L later)
    c_k = sum_i q_i v_{k-N+i}                (one period later, low-passed)
    r'_k = r_k + c_k                          (the reference the controller gets)

Q is zero-phase although the stage is causal: c_k needs v up to k - N + M, known since sample
k - N + M + L < k (the period delay is the preview; hence M + L <= N - 1). Convergence (and no slow
long-run divergence) needs |Q(w)| |1 - k_r e^{jwL} T(w)| < 1 at every frequency, T the loop's response
from the reference the controller gets to its reading: |Q| <= 1 by construction (its taps are scaled
so), k_r in (0, 1], and the lead L compensates the loop's phase lag (its group delay in samples;
``lead_for`` estimates it from the loop's linearisation). The Q cutoff bounds the learned bandwidth:
below it the periodic error is rejected, above it noise and model error are not accumulated.

The stage only changes the reference's value, not the derivatives given to the controller (the
correction is learned through the loop as it is). Its state holds two ring buffers (N + M + 1 and
L + 1 samples); periods up to :data:`MAX_SAMPLES` samples are accepted.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numba as nb
import numpy as np

from .._validation import dataclass_kwargs, integer, real
from ..errors import ParameterError
from .layout import Layout

__all__ = ["RepetitiveParams", "with_repetitive", "repeat", "RC_PARAMS", "RC_STATE", "MAX_SAMPLES", "q_filter",
           "off_kernel"]

#: the longest period accepted, in samples (the state holds about this many doubles, twice: 16 MB)
MAX_SAMPLES = 1_000_000

# packed parameters and state of the repetitive stage (binds _RC_ON, ... here; the C enums RCP_*, RCS_*)
RC_PARAMS = Layout("ON N B NC M L KR A", c_prefix="RCP_", tail="TAPS", prefix="_RC_", bind=globals())
RC_STATE = Layout("K RS", c_prefix="RCS_", tail="BUF", prefix="_RC_S", bind=globals())


@nb.njit(cache=True)
def repeat(g, m, y, r, r_dot, r_ddot):
    """one period of the repetitive stage before the controller: the reference it gets [m]"""
    if g[_RC_ON] == 0.0:
        return r
    k = int(m[_RC_SK])
    n = int(g[_RC_N])
    nb_ = int(g[_RC_B])
    nc = int(g[_RC_NC])
    mq = int(g[_RC_M])
    lead = int(g[_RC_L])
    # the target of the reading: r through the known sensor lag (A = 0: none)
    if math.isfinite(r):
        if k == 0:
            m[_RC_SRS] = r
        else:
            m[_RC_SRS] = g[_RC_A] * m[_RC_SRS] + (1.0 - g[_RC_A]) * r
    # the correction of this sample: the zero-phase Q over the memory one period ago
    # (taps of samples before the first one see an empty memory; the ring index wraps without a modulo)
    c = 0.0
    j0 = k - n - mq
    i0 = 0
    if j0 < 0:
        i0 = -j0
    at = (j0 + i0) % nb_
    for i in range(i0, 2 * mq + 1):
        c += g[_RC_TAPS + i] * m[_RC_SBUF + at]
        at += 1
        if at == nb_:
            at = 0
    m[_RC_SBUF + nb_ + k % nc] = c
    # learn: the correction of the sample L ago, with this sample's error
    if k >= lead:
        j = k - lead
        v = m[_RC_SBUF + nb_ + j % nc]
        e = m[_RC_SRS] - y
        if math.isfinite(e):
            v += g[_RC_KR] * e
        m[_RC_SBUF + j % nb_] = v
    m[_RC_SK] = k + 1.0
    return r + c


def q_filter(cutoff: float, fs: float) -> np.ndarray:
    """the 2M + 1 taps of the zero-phase low-pass Q: a Hamming-windowed sinc of cutoff ``cutoff`` [Hz] at
    ``fs`` [Hz], M = ceil(fs / cutoff), scaled so that |Q(w)| <= 1 at every frequency (no growth
    anywhere over many periods) and Q(0) is as close to 1 as that allows"""
    mq = int(math.ceil(fs / cutoff))
    i = np.arange(-mq, mq + 1)
    wc = 2.0 * cutoff / fs
    taps = wc * np.sinc(wc * i) * np.hamming(2 * mq + 1)
    taps /= taps.sum()
    w = np.linspace(0.0, math.pi, 8 * (2 * mq + 1) + 1)
    peak = float(np.max(np.abs(np.cos(np.outer(w, i)) @ taps)))
    return taps / max(1.0, peak)


def _samples_per_period(period: float, fs: float) -> int:
    n = period * fs
    k = int(round(n))
    if abs(n - k) > 1e-6 * max(1.0, n):
        raise ParameterError(f"repetitive period={period!r} s must be a whole number of samples at fs={fs:g} Hz "
                             f"(period*fs = {n:.6g})")
    return k


@dataclass(frozen=True, slots=True, kw_only=True)
class RepetitiveParams:
    """Settings of the repetitive stage (see the module docstring); ``controller.repetitive = params``
    switches it on for that controller (None: off)."""

    period: float
    """period of the reference [s] (a whole number of samples at the controller's rate)"""
    gain: float = 0.5
    """learning gain k_r, in (0, 1]"""
    cutoff: float = 500.0
    """cutoff of the zero-phase FIR low-pass Q [Hz] (below fs/4)"""
    lead: int = 12
    """phase lead L [samples]: about the loop's group delay from reference to reading"""
    sensor_bandwidth: float | None = None
    """known first-order bandwidth of the sensor [Hz]: the reading is made to follow r through it, so that
    the true displacement follows r (None: the reading follows r)"""

    def __post_init__(self):
        object.__setattr__(self, "period", real("repetitive period", self.period, positive=True))
        object.__setattr__(self, "gain", real("repetitive gain", self.gain, positive=True, high=1.0))
        object.__setattr__(self, "cutoff", real("repetitive cutoff", self.cutoff, positive=True))
        object.__setattr__(self, "lead", integer("repetitive lead", self.lead, low=0))
        if self.sensor_bandwidth is not None:
            object.__setattr__(self, "sensor_bandwidth", real("repetitive sensor_bandwidth", self.sensor_bandwidth,
                                                              positive=True))

    # -- kernel data ------------------------------------------------------------------------------
    def samples(self, fs: float) -> int:
        """samples per period N at ``fs`` [Hz]"""
        return _samples_per_period(self.period, fs)

    def pack(self, fs: float) -> np.ndarray:
        """the packed parameters at ``fs`` [Hz]; a period, cutoff or lead the stage cannot realise is a
        ParameterError naming it"""
        fs = real("fs", fs, positive=True)
        n = self.samples(fs)
        if n > MAX_SAMPLES:
            raise ParameterError(f"repetitive period={self.period!r} s is {n} samples at fs={fs:g} Hz; at most "
                                 f"{MAX_SAMPLES} are supported")
        if not self.cutoff < fs / 4.0:
            raise ParameterError(f"repetitive cutoff={self.cutoff:g} Hz must be below fs/4 = {fs / 4:g} Hz")
        taps = q_filter(self.cutoff, fs)
        mq = (taps.shape[0] - 1) // 2
        if mq + self.lead > n - 1:
            raise ParameterError(f"repetitive period={self.period!r} s ({n} samples at {fs:g} Hz) is too short for "
                                 f"the Q filter ({mq} samples each side at cutoff={self.cutoff:g} Hz) plus "
                                 f"lead={self.lead}: M + L must be <= N - 1; raise the cutoff or lower the lead")
        g = np.zeros(RC_PARAMS.size + taps.shape[0])
        g[_RC_ON] = 1.0
        g[_RC_N], g[_RC_B], g[_RC_NC] = n, n + mq + 1, self.lead + 1
        g[_RC_M], g[_RC_L], g[_RC_KR] = mq, self.lead, self.gain
        if self.sensor_bandwidth is not None:
            # first-order lag of time constant tau on the samples: a / (1 - a) = tau fs samples of delay
            d = fs / (2.0 * math.pi * self.sensor_bandwidth)
            g[_RC_A] = d / (1.0 + d)
        g[RC_PARAMS.size:] = taps
        return g

    def state0(self, fs: float) -> np.ndarray:
        """the initial state at ``fs`` [Hz] (empty memory)"""
        g = self.pack(fs)
        return np.zeros(RC_STATE.size + int(g[_RC_B]) + int(g[_RC_NC]))

    # -- files ------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready dict (SI units; lead in samples)"""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> "RepetitiveParams":
        """the settings of the dict ``d`` that :meth:`to_dict` wrote; unknown keys are an error"""
        d = dataclass_kwargs(cls, d, "repetitive")
        if "period" not in d:
            raise ParameterError("repetitive needs its 'period' [s]")
        return cls(**d)


def off_kernel() -> tuple[np.ndarray, np.ndarray]:
    """(packed parameters, initial state) of a switched-off stage"""
    return np.zeros(RC_PARAMS.size), np.zeros(RC_STATE.size)


def as_repetitive(value) -> RepetitiveParams | None:
    """``value`` as RepetitiveParams: None (off), RepetitiveParams, a dict (``from_dict``) or a period [s]"""
    if value is None or isinstance(value, RepetitiveParams):
        return value
    if isinstance(value, dict):
        return RepetitiveParams.from_dict(value)
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return RepetitiveParams(period=value)
    raise ParameterError(f"repetitive must be RepetitiveParams, a dict, a period [s] or None, got "
                         f"{type(value).__name__}")


def with_repetitive(controller, period: float, **settings):
    """a new controller of ``controller``'s family and gains (a controller or a gain set; a controller's
    supervisor is kept) with the repetitive stage ``RepetitiveParams(period=period, **settings)`` on

    ``period`` [s]; ``settings``: the other :class:`RepetitiveParams` fields (gain, cutoff [Hz], lead
    [samples], sensor_bandwidth [Hz]).
    """
    from .registry import family_of

    gains = getattr(controller, "gains", controller)
    fam = family_of(type(gains))
    if fam is None:
        raise ParameterError(f"with_repetitive needs a controller or gain set of a registered family, got "
                             f"{type(controller).__name__}")
    ctrl = fam.make(gains)
    if controller is not gains and hasattr(controller, "supervisor"):
        ctrl.supervisor = controller.supervisor
    names = {f.name for f in dataclasses.fields(RepetitiveParams)} - {"period"}
    unknown = sorted(set(settings) - names)
    if unknown:
        raise ParameterError(f"with_repetitive: unknown setting(s) {unknown}; expected some of {sorted(names)}")
    ctrl.repetitive = RepetitiveParams(period=period, **settings)
    return ctrl
