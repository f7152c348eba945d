"""Input-side hysteresis: play operators on the input before a family's dynamics (a Hammerstein chain).

    w = (1 - sum_i w_i) u + sum_i w_i F_{r_i}[u],      0 <= w_i, sum_i w_i < 1,

u the (held) input [input unit], F_r the play operator of radius r [input unit] (rate-independent,
exact on the held samples), w the input the family's dynamics see. This is the structure of
:attr:`piezostage.models.Realism.input_play` (the twin's input-side Prandtl-Ishlinskii hysteresis),
and the model stores it in the same form: ``IdentifiedModel.input_play`` = ((radius, weight), ...).
Piezo stacks whose hysteresis sits between the voltage and the force (charge-voltage hysteresis of
the ceramic) have this structure; the hysteresis-friction of Eq. (6) acts on the output side and
cannot absorb it (the radii are in volts, not in metres).

The radii sit on a fixed grid over the record's input range (:func:`play_radii`); the weights are
fitted with the dynamics. With positive weights and sum < 1 the operator's loading curve is
strictly increasing and its analytic inverse exists (:meth:`~piezostage.models.hysteresis.
PrandtlIshlinskii.inverse`), which the controllers use to compensate it (:func:`inverse_play`).
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..models.hysteresis import PrandtlIshlinskii, check_input_play, play_outputs

__all__ = ["INPUT_HYSTERESIS", "play_radii", "play_columns", "play_input", "check_input_play", "inverse_play",
           "MAX_WEIGHT_SUM"]

#: the input-side structures an estimator offers (None: none)
INPUT_HYSTERESIS = (None, "play")
#: upper bound of the summed play weights (the input keeps at least 1 - this of its own weight)
MAX_WEIGHT_SUM = 0.9


def play_radii(u, n: int) -> tuple[float, ...]:
    """``n`` play radii [input unit] on a fixed grid over the input's range: (i - 1/2) / n of half
    the span, i = 1..n (a play whose radius exceeds half the span never reverses on the record)"""
    span = float(np.ptp(np.asarray(u, dtype=float)))
    if not span > 0:
        raise ParameterError("input-side play operators need an input that moves (the record's input is constant)")
    return tuple(float((i - 0.5) / n * 0.5 * span) for i in range(1, n + 1))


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
