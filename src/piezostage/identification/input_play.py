"""Input-side hysteresis: play operators on the input before a family's dynamics (a Hammerstein chain).

    w = (1 - sum_i w_i) u + sum_i w_i F_{r_i}[u],      0 <= w_i, sum_i w_i < 1,

u the (held) input [input unit], F_r the play operator of radius r [input unit] (rate-independent,
exact on the held samples), w the input the family's dynamics see. This is the structure of
:attr:`piezostage.models.Realism.input_play` (the twin's input-side Prandtl-Ishlinskii hysteresis),
and the model stores it in the same form: ``IdentifiedModel.input_play`` = ((radius, weight), ...).
Piezo stacks whose hysteresis sits between the voltage and the force (charge-voltage hysteresis of
the ceramic) have this structure; the hysteresis-friction of Eq. (6) acts on the output side and
cannot absorb it (the radii are in volts, not in metres).

The radii are selected, not fixed: the weights are first fitted on a grid ``PLAY_GRID_FACTOR`` times as
fine as the number of plays (:func:`fit_play_grid`: bounded Gauss-Newton on the output error, weights >= 0),
the contiguous runs of nonzero weights are merged into one play each (:func:`merge_plays`: radius the
weight-averaged one, weight the sum; at most the requested number), and the merged radii and weights are
polished with the dynamics. With positive weights and sum < 1 the operator's loading curve is
strictly increasing and its analytic inverse exists (:meth:`~piezostage.models.hysteresis.
PrandtlIshlinskii.inverse`), which the controllers use to compensate it (:func:`inverse_play`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..models.hysteresis import PrandtlIshlinskii, check_input_play, play_outputs

__all__ = ["INPUT_HYSTERESIS", "play_radii", "fit_play_grid", "merge_plays", "PLAY_GRID_FACTOR", "MERGE_TOL",
           "play_columns", "play_input", "check_input_play", "inverse_play", "MAX_WEIGHT_SUM"]

#: the input-side structures an estimator offers (None: none)
INPUT_HYSTERESIS = (None, "play")
#: upper bound of the summed play weights (the input keeps at least 1 - this of its own weight)
MAX_WEIGHT_SUM = 0.9
#: the candidate grid of the radius selection has this many radii per requested play (odd: the coarse
#: grid of :func:`play_radii` is part of it)
PLAY_GRID_FACTOR = 5
#: a grid weight below this fraction of the summed weights counts as zero when the plays are merged
MERGE_TOL = 1e-3


def play_radii(u, n: int) -> tuple[float, ...]:
    """``n`` play radii [input unit] on a fixed grid over the input's range: (i - 1/2) / n of half
    the span, i = 1..n (a play whose radius exceeds half the span never reverses on the record)"""
    span = float(np.ptp(np.asarray(u, dtype=float)))
    if not span > 0:
        raise ParameterError("input-side play operators need an input that moves (the record's input is constant)")
    return tuple(float((i - 0.5) / n * 0.5 * span) for i in range(1, n + 1))


def fit_play_grid(resid, n: int, w0=None, *, max_sum: float = MAX_WEIGHT_SUM, iterations: int = 4,
                  step: float = 0.01) -> tuple[np.ndarray, float, int]:
    """weights ``w`` (n,) >= 0 with sum <= ``max_sum`` that minimise |resid(w)|^2, ``resid`` the output
    error [output unit] of the model whose input plays have these weights on a fixed radius grid. The
    input after the plays is linear in the weights and the dynamics nearly so: Gauss-Newton on the
    forward-difference Jacobian (``step`` in weight), each step a bounded linear least-squares problem
    (bvls), halved until the cost decreases; at most ``iterations`` steps. Returns (w, cost |r|^2,
    evaluations of ``resid``)."""
    w = np.zeros(n) if w0 is None else np.clip(np.asarray(w0, dtype=float), 0.0, max_sum)
    r = np.asarray(resid(w), dtype=float)
    cost, nev = float(r @ r), 1
    from scipy.optimize import lsq_linear

    for _ in range(iterations):
        J = np.empty((r.size, n))
        for j in range(n):
            wj = w.copy()
            wj[j] += step
            J[:, j] = (np.asarray(resid(wj), dtype=float) - r) / step
        nev += n
        sc = np.sqrt(np.sum(J * J, axis=0))
        sc[sc == 0] = 1.0
        target = J @ w - r
        new = lsq_linear(J / sc, target, bounds=(0.0, np.inf), method="bvls").x / sc
        if new.sum() > max_sum:
            new *= max_sum / new.sum()
        improved = False
        for _ in range(4):  # step halving
            r2 = np.asarray(resid(new), dtype=float)
            nev += 1
            c2 = float(r2 @ r2)
            if c2 < cost:
                improved = c2 < cost * (1.0 - 1e-6)
                w, r, cost = new, r2, c2
                break
            new = 0.5 * (new + w)
        if not improved:
            break
    return w, cost, nev


def merge_plays(radii, weights, n_max: int, *, tol: float = MERGE_TOL) -> tuple[tuple[float, float], ...]:
    """((radius, weight), ...) of at most ``n_max`` plays from weights on an increasing ``radii`` grid:
    weights below ``tol`` x their sum count as zero, each contiguous run of the others becomes one play
    (radius the weight-averaged radius of the run, weight its sum), and while there are more than
    ``n_max`` the two neighbours whose merge moves the least weighted radius are merged the same way
    (Ward's criterion in one dimension: w1 w2 / (w1 + w2) (r2 - r1)^2, so a small spurious weight joins
    its neighbour instead of pulling two large ones together)"""
    r = np.asarray(radii, dtype=float)
    w = np.asarray(weights, dtype=float)
    if r.shape != w.shape or np.any(np.diff(r) <= 0):
        raise ParameterError("merge_plays needs increasing radii and one weight per radius")
    total = float(w.sum())
    if not total > 0:
        return ()
    keep = w > tol * total
    runs: list[list[tuple[float, float]]] = []
    for j in range(r.size):
        if keep[j]:
            if runs and keep[j - 1] and j > 0:
                runs[-1].append((r[j], w[j]))
            else:
                runs.append([(r[j], w[j])])
    plays = [(sum(a * b for a, b in g) / sum(b for _, b in g), sum(b for _, b in g)) for g in runs]
    while len(plays) > n_max:
        i = int(np.argmin([a[1] * b[1] / (a[1] + b[1]) * (b[0] - a[0]) ** 2 for a, b in zip(plays, plays[1:])]))
        (r1, w1), (r2, w2) = plays[i], plays[i + 1]
        plays[i:i + 2] = [((r1 * w1 + r2 * w2) / (w1 + w2), w1 + w2)]
    return tuple((float(a), float(b)) for a, b in plays)


def play_columns(ui: np.ndarray, u_before: float, radii, *, periodic: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(D (len(ui), n), D_before (n,)): D_i = F_{r_i}[u] - u along ``ui`` and for the value
    ``u_before`` held before it. The plays start relaxed at rest (zero state) before ``u_before``;
    ``periodic``: ``ui`` holds whole periods, the plays are run over three copies and the last is
    returned (steady state)"""
    ui = np.ascontiguousarray(ui, dtype=float)
    r = np.asarray(radii, dtype=float)
    if periodic:
        path = np.concatenate(([u_before], np.tile(ui, 3)))
        F = play_outputs(path, r)
        return F[-ui.size:] - ui[:, None], F[-ui.size - 1] - path[-ui.size - 1]
    path = np.concatenate(([u_before], ui))
    F = play_outputs(path, r) - path[:, None]
    return F[1:], F[0]


def play_input(ui: np.ndarray, u_before: float, input_play, *, periodic: bool = False) -> tuple[np.ndarray, float]:
    """(w, w_before): the input the dynamics see for ``ui`` (and for the value held before it),
    ``input_play`` = ((radius, weight), ...); ``ui`` itself when it is empty"""
    if not input_play:
        return ui, u_before
    r = [p[0] for p in input_play]
    w = np.array([p[1] for p in input_play], dtype=float)
    D, Db = play_columns(ui, u_before, r, periodic=periodic)
    return ui + D @ w, float(u_before + Db @ w)


def inverse_play(input_play) -> PrandtlIshlinskii:
    """the analytic inverse of the input-side operator (w -> u), a Prandtl-Ishlinskii operator in
    the input unit (Krejci & Kuhnen 2001; exists because the weights are >= 0 and sum < 1)"""
    pairs = check_input_play(input_play)
    if not pairs:
        return PrandtlIshlinskii.from_arrays(1.0, (), ())
    order = sorted(pairs)
    p0 = 1.0 - sum(w for _, w in order)
    fwd = PrandtlIshlinskii.from_arrays(p0, [w for _, w in order], [r for r, _ in order])
    return fwd.inverse()
