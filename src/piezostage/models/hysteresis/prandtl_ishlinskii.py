"""Prandtl-Ishlinskii (PI) hysteresis: play operators, the analytic inverse and least-squares fits.

    Gamma[w](t) = p0 w(t) + sum_i p_i F_{r_i}[w](t),
    F_r[w](t)   = max(w(t) - r, min(w(t) + r, F_r[w](t-)))          (play operator, threshold r >= 0)

The operator is rate-independent and exact on sampled paths (the play only depends on the values
visited). Its inverse (Krejci & Kuhnen 2001, METHOD §5 B3) is again a PI operator, with
S_i = p0 + sum_{j<=i} p_j (the slope of the loading curve beyond r_i):

    p0' = 1/p0,   p_i' = -p_i / (S_i S_{i-1}),   r_i' = p0 r_i + sum_{j<=i} p_j (r_i - r_j),

i.e. r_i' is the loading curve at r_i (METHOD writes the sum with j from 0, the r_0 = 0 operator
carrying the linear weight). It exists when every S_i > 0 (strictly increasing loading curve).

Units are those of the application: ``w`` in the input unit (e.g. V), the output in the output
unit, weights in output/input unit, thresholds in the input unit. A threshold r = 0 makes a play
operator the identity, F_0[w] = w, so its weight simply adds to p0.

Fitting: :func:`fit_prandtl_ishlinskii` (forward model y = Gamma[w] + offset, optionally
nonnegative weights) and :func:`fit_direct_inverse` (the "direct inverse" of METHOD §5 B3: least
squares of u on [w, F_{r_i}[w]], u the actuator input, w the linear-equivalent input built from
the measured displacement).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..._validation import finite_array, integer, real
from ...errors import IdentificationError, ParameterError
from . import _kernels as K
from ._kernels import pi_step
from .base import HysteresisModel

__all__ = ["PIParams", "PrandtlIshlinskii", "pi_step", "default_thresholds", "play_outputs",
           "fit_prandtl_ishlinskii", "fit_direct_inverse", "check_input_play"]


def check_input_play(pairs) -> tuple[tuple[float, float], ...]:
    """input-side play operators ``pairs`` = ((radius > 0 [input unit], weight >= 0 [-]), ...) with
    summed weights < 1 (the operator (1 - sum w_i) u + sum w_i F_{r_i}[u] and its inverse exist), as a
    tuple of float pairs; None is no operator"""
    if pairs is None:
        return ()
    if isinstance(pairs, (str, bytes)) or not hasattr(pairs, "__iter__"):
        raise ParameterError(f"input_play must be a sequence of (radius, weight) pairs, got {pairs!r}")
    out = []
    for i, p in enumerate(pairs):
        try:
            r, w = (float(v) for v in p)
        except (TypeError, ValueError):
            raise ParameterError(f"input_play[{i}] must be a (radius, weight) pair, got {p!r}") from None
        if not (r > 0 and np.isfinite(r)) or not (w >= 0 and np.isfinite(w)):
            raise ParameterError(f"input_play[{i}] needs radius > 0 and weight >= 0, got ({r!r}, {w!r})")
        out.append((r, w))
    if sum(w for _, w in out) >= 1.0:
        raise ParameterError(f"input_play weights must sum to less than 1, got {sum(w for _, w in out):.6g}")
    return tuple(out)


def _float_tuple(name: str, values) -> tuple[float, ...]:
    return tuple(float(v) for v in finite_array(name, values, ndim=1))


@dataclass(frozen=True, slots=True, kw_only=True)
class PIParams:
    """Weights and thresholds of a Prandtl-Ishlinskii operator p0 w + sum_i p_i F_{r_i}[w]."""

    p0: float
    """weight of the linear term [output unit / input unit]"""
    weights: tuple[float, ...]
    """play-operator weights p_i [output unit / input unit], any sign"""
    thresholds: tuple[float, ...]
    """play-operator thresholds r_i [input unit], >= 0 and strictly increasing"""

    def __post_init__(self):
        object.__setattr__(self, "p0", real("p0", self.p0))
        w = _float_tuple("weights", self.weights)
        r = _float_tuple("thresholds", self.thresholds)
        if len(w) != len(r):
            raise ParameterError(f"weights and thresholds must have the same length, got {len(w)} and {len(r)}")
        if any(v < 0 for v in r):
            raise ParameterError(f"thresholds must be >= 0, got {r}")
        if any(b <= a for a, b in zip(r, r[1:])):
            raise ParameterError(f"thresholds must be strictly increasing, got {r}")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "thresholds", r)

    @property
    def n_operators(self) -> int:
        """number of play operators"""
        return len(self.weights)

    def arrays(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(p0, weights (n,) float64, thresholds (n,) float64) as used by :func:`pi_step`"""
        return self.p0, np.array(self.weights, dtype=np.float64), np.array(self.thresholds, dtype=np.float64)

    def slopes(self) -> np.ndarray:
        """loading-curve slopes S_i = p0 + sum_{j<=i} p_j beyond each threshold [output/input unit]"""
        return self.p0 + np.cumsum(np.asarray(self.weights, dtype=float))

    def loading_curve(self, r) -> np.ndarray:
        """initial loading curve phi(r) = p0 r + sum_i p_i max(r - r_i, 0) [output unit] at r >= 0 [input unit]"""
        r = np.asarray(r, dtype=float)
        out = self.p0 * r
        for p, ri in zip(self.weights, self.thresholds):
            out = out + p * np.maximum(r - ri, 0.0)
        return out


@dataclass(frozen=True, slots=True, kw_only=True)
class PrandtlIshlinskii(HysteresisModel):
    """Prandtl-Ishlinskii operator w -> p0 w + sum_i p_i F_{r_i}[w] with play states ``states0``.

    State layout: the n play-operator outputs F_{r_i} [input unit] (default zeros, the virgin
    state at w = 0). The first sample clamps each state into [w - r_i, w + r_i].

    >>> pi = PrandtlIshlinskii(PIParams(p0=1.0, weights=(0.5,), thresholds=(1.0,)))
    >>> pi.simulate([2.0, 0.0, 2.0]).tolist()   # play: 1, then 1 (inside the band), then 1
    [2.5, 0.5, 2.5]
    >>> w = np.linspace(0.0, 3.0, 7)
    >>> bool(np.allclose(pi.inverse().simulate(pi.simulate(w)), w))
    True
    """

    params: PIParams = field(kw_only=False)
    """weights and thresholds"""
    states0: tuple[float, ...] | None = None
    """initial play-operator outputs [input unit]; None = zeros"""

    def __post_init__(self):
        if not isinstance(self.params, PIParams):
            raise TypeError(f"params must be a PIParams, got {type(self.params).__name__}")
        n = self.params.n_operators
        if self.states0 is None:
            object.__setattr__(self, "states0", (0.0,) * n)
        else:
            s = _float_tuple("states0", self.states0)
            if len(s) != n:
                raise ParameterError(f"states0 must have one entry per play operator ({n}), got {len(s)}")
            object.__setattr__(self, "states0", s)

    @classmethod
    def from_arrays(cls, p0: float, weights, thresholds, *, states0=None) -> "PrandtlIshlinskii":
        """shortcut for ``PrandtlIshlinskii(PIParams(p0=, weights=, thresholds=), states0=)``"""
        return cls(PIParams(p0=p0, weights=weights, thresholds=thresholds), states0=states0)

    def init_state(self) -> np.ndarray:
        """the n initial play outputs [input unit]"""
        return np.array(self.states0, dtype=np.float64)

    def step(self, state, w) -> tuple[float, np.ndarray]:
        """one sample ``w`` [input unit]; returns (output [output unit], new play states)"""
        st = self._state(state, self.params.n_operators)
        w = self._sample(w)
        p0, pw, pr = self.params.arrays()
        y = pi_step(p0, pw, pr, st, w)
        return float(y), st

    def simulate(self, w, *, state=None) -> np.ndarray:
        """output [output unit] after each sample of ``w`` [input unit] (compiled loop)"""
        x = self._path(w)
        st = self._state(state, self.params.n_operators)
        p0, pw, pr = self.params.arrays()
        out = np.empty_like(x)
        K.pi_simulate(p0, pw, pr, st, x, out)
        return out

    def play_outputs(self, w, *, state=None) -> np.ndarray:
        """play outputs F_{r_i}[w] [input unit] along ``w``, shape (len(w), n)

        ``state``: the play operators' states to start from [input unit] (default the operator's own).
        """
        x = self._path(w)
        st = self._state(state, self.params.n_operators)
        out = np.empty((x.shape[0], self.params.n_operators))
        K.play_matrix(self.params.arrays()[2], st, x, out)
        return out

    def inverse(self) -> "PrandtlIshlinskii":
        """the analytic inverse PI operator (Krejci & Kuhnen 2001), output -> input.

        Zero thresholds are merged into the linear weight first (F_0[w] = w). The initial states of
        the inverse are s'_i = S_i s_i + sum_{j>i} p_j s_j, which makes Gamma^-1[Gamma[w]] = w
        exactly whenever the forward initial states are reachable by some input history (e.g. all
        zero); raises :class:`ParameterError` unless every loading-curve slope S_i is > 0.
        """
        p = self.params
        w = np.array(p.weights, dtype=float)
        r = np.array(p.thresholds, dtype=float)
        s = np.array(self.states0, dtype=float)
        zero = r == 0.0
        p0 = p.p0 + float(w[zero].sum())
        w, r, s = w[~zero], r[~zero], s[~zero]
        S = p0 + np.cumsum(w)
        S_prev = np.concatenate(([p0], S[:-1]))
        if not p0 > 0 or np.any(S <= 0):
            raise ParameterError("the PI operator is not invertible: the loading-curve slopes "
                                 f"p0 + sum_(j<=i) p_j must all be > 0, got {np.concatenate(([p0], S)).tolist()}")
        w_inv = -w / (S * S_prev)
        cw = np.cumsum(w)
        cwr = np.cumsum(w * r)
        r_inv = p0 * r + cw * r - cwr
        tail = np.concatenate((np.cumsum((w * s)[::-1])[::-1][1:], [0.0])) if w.size else w
        s_inv = S * s + tail
        return PrandtlIshlinskii(PIParams(p0=1.0 / p0, weights=w_inv, thresholds=r_inv), states0=s_inv)


# ------------------------------------------------------------------------------------------------
# fitting helpers
# ------------------------------------------------------------------------------------------------
def default_thresholds(w, n_operators: int = 10) -> np.ndarray:
    """r_i = i * span / (2 n), i = 0 .. n-1, with span = max(w) - min(w) [input unit] (METHOD §5 B3)

    ``n_operators``: the number of play operators n.
    """
    x = finite_array("w", w, ndim=1)
    n = integer("n_operators", n_operators, low=1)
    span = float(x.max() - x.min()) if x.size else 0.0
    if not span > 0:
        raise ParameterError(f"w must span a nonzero interval to place thresholds, got span {span!r}")
    return np.arange(n) * span / (2.0 * n)


def play_outputs(w, thresholds, *, states0=None) -> np.ndarray:
    """play-operator outputs F_{r_i}[w] [input unit] along ``w``, shape (len(w), n); initial
    states ``states0`` (default zeros) [input unit]

    ``thresholds``: the play radii r_i [input unit], one per operator.
    """
    return PrandtlIshlinskii(PIParams(p0=0.0, weights=np.zeros(len(np.atleast_1d(thresholds))),
                                      thresholds=thresholds), states0=states0).play_outputs(w)


def _fit_pi(w, y, n_operators, thresholds, nonnegative, offset, yname):
    x = np.ascontiguousarray(finite_array("w", w, ndim=1))
    t = finite_array(yname, y, ndim=1)
    if t.shape != x.shape:
        raise ParameterError(f"w and {yname} must have the same shape, got {x.shape} and {t.shape}")
    if thresholds is None:
        thresholds = default_thresholds(x, n_operators)
    params0 = PIParams(p0=0.0, weights=np.zeros(len(np.atleast_1d(thresholds))), thresholds=thresholds)
    r = np.array(params0.thresholds)
    F = play_outputs(x, r)
    active = r > 0.0            # a zero threshold duplicates the linear column; its weight is 0
    cols = [x[:, None], F[:, active]]
    scale = max(float(np.max(np.abs(x))), 1e-300)
    if offset:
        cols.append(np.full((x.size, 1), scale))
    A = np.hstack(cols)
    n_unknown = A.shape[1]
    if x.size < n_unknown:
        raise IdentificationError(f"need at least {n_unknown} samples to fit {n_unknown} coefficients, got {x.size}")
    if nonnegative:
        from scipy.optimize import lsq_linear

        lb = np.zeros(n_unknown)
        if offset:
            lb[-1] = -np.inf
        res = lsq_linear(A, t, bounds=(lb, np.full(n_unknown, np.inf)), method="bvls", tol=1e-12)
        if not res.success:
            raise IdentificationError(f"bounded least squares failed: {res.message}")
        coef = res.x
    else:
        coef, *_ = np.linalg.lstsq(A, t, rcond=None)
    if not np.all(np.isfinite(coef)):
        raise IdentificationError("least squares returned non-finite coefficients")
    weights = np.zeros(r.size)
    weights[active] = coef[1:1 + int(active.sum())]
    off = float(coef[-1] * scale) if offset else 0.0
    return PrandtlIshlinskii(PIParams(p0=float(coef[0]), weights=weights, thresholds=r)), off


def fit_prandtl_ishlinskii(w, y, n_operators: int = 10, thresholds=None, nonnegative: bool = True,
                           offset: bool = True) -> tuple[PrandtlIshlinskii, float]:
    """Least-squares fit of y ~ p0 w + sum_i p_i F_{r_i}[w] + offset, play states starting at zero.

    Parameters
    ----------
    w : array (n,)
        input path [input unit] (e.g. voltage [V]).
    y : array (n,)
        output [output unit] (e.g. displacement [m]).
    n_operators : int
        number of play operators when ``thresholds`` is None.
    thresholds : array or None
        thresholds r_i [input unit]; default :func:`default_thresholds` (r_0 = 0 included; an
        operator with r = 0 equals the linear term, so its weight is reported as 0).
    nonnegative : bool
        constrain p0 and p_i >= 0 (bounded-variable least squares); the offset stays free.
    offset : bool
        fit a constant output offset [output unit].

    Returns
    -------
    (PrandtlIshlinskii, offset [output unit])
    """
    return _fit_pi(w, y, n_operators, thresholds, bool(nonnegative), bool(offset), "y")


def fit_direct_inverse(w, u, n_operators: int = 10, thresholds=None, offset: bool = True,
                       nonnegative: bool = False) -> tuple[PrandtlIshlinskii, float]:
    """The "direct inverse" of METHOD §5 B3: least squares of u on [w, F_{r_i}[w]] (+ offset).

    ``w`` [V] is the linear-equivalent input built from the measured displacement, e.g.
    (k x + Psi(x))/g_u, and ``u`` [V] the applied input; the returned operator maps a desired
    linear-equivalent input to the voltage, u ~ Gamma_inv[w] + offset. Inverse weights are usually
    negative, hence unconstrained by default. ``thresholds`` default to :func:`default_thresholds`
    of ``w`` (use an excitation spanning the reference's displacement interval). Returns
    (PrandtlIshlinskii, offset [V]).

    ``n_operators``: play operators of the inverse (with the default thresholds); ``nonnegative``:
    constrain the weights to be >= 0 (bounded least squares).
    """
    return _fit_pi(w, u, n_operators, thresholds, bool(nonnegative), bool(offset), "u")
