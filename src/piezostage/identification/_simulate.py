"""Open-loop simulators shared by the families (private): the StageParams plant and the
quasi-static hysteresis maps.

* :func:`stage_row`, :func:`simulate_full`: the stage of Eq. (6) (``models._kernels.plant_rhs``,
  the digital twin's own right-hand side) integrated with RK4, used by ``hfm`` and by ``linear``
  (hysteresis coefficients zero);
* :func:`simulate_qs`: the rate-independent maps of ``hfm`` and ``bouc-wen`` (exact z-increments);
* :func:`stage_params_from_json`: the StageParams of a MODEL.json ``parameters`` block;
* :data:`NOMINAL`: the nominal parameter set, whose k/m and c/m quasi-static models state.
"""

from __future__ import annotations

import numpy as np

from ..models._kernels import N_PLANT_P
from ..models.params import IDX, N_STAGE_P, StageParams, pack_stage
from . import _kernels as K
from .upsample import fine_input

__all__ = ["NOMINAL", "stage_row", "simulate_full", "simulate_qs", "stage_params_from_json"]

NOMINAL = StageParams()


def stage_params_from_json(d: dict) -> StageParams:
    """the StageParams of a MODEL.json ``parameters`` block ({name: {"value", "unit"}}); extra
    entries (derived g_u, c, gain) are ignored, missing fields are an error"""
    names = set(StageParams().to_dict())
    vals = {k: float(v["value"]) for k, v in d.items() if k in names}
    missing = sorted(names - set(vals))
    if missing:
        raise ValueError(f"parameters {missing} missing")
    return StageParams.from_dict(vals)


def stage_row(p: StageParams) -> np.ndarray:
    """the bare-model plant row of ``p`` (no realism items, no input limits)"""
    r = np.zeros(N_PLANT_P)
    r[:N_STAGE_P] = pack_stage(p)
    r[IDX["u_min"]] = -1e300
    r[IDX["u_max"]] = 1e300
    return r


def simulate_full(row, u, dt, substeps, *, hold="zoh", periodic=False, uh=None, x0=None, frac=0.0,
                  u_before=None) -> np.ndarray:
    """full-dynamics open-loop output x [m] at the samples of ``u``.

    ``frac`` (0 <= frac < 1): a further delay of the input by that fraction of a sample (``u`` is
    already delayed by the whole samples). With ``hold="zoh"`` each held value switches ``frac*dt``
    after its sampling instant (``u_before``, default u[0] or u[-1] if ``periodic``, is held until
    the first switch); with ``hold="smooth"`` the interpolated input is delayed (``uh``, if given, is
    the fine-grid input already delayed)."""
    n = u.size
    out = np.empty((n, 3))
    h = dt / substeps
    x0 = np.zeros(3) if x0 is None else np.asarray(x0, dtype=float)
    if hold == "zoh":
        if u_before is None:
            u_before = u[-1] if periodic else u[0]
        K.hfm_open_loop(row, u, True, h, substeps, x0, out, float(frac), float(u_before))
    else:
        if uh is None:
            uh = fine_input(u, 2 * substeps, periodic=periodic, frac=frac)
        K.hfm_open_loop(row, uh, False, h, substeps, x0, out, 0.0, 0.0)
    return out[:, 0]


def simulate_qs(q, u, *, kind=K.QS_HFM, x0=None) -> np.ndarray:
    """quasi-static output x [m] at the samples of ``u`` (``q`` = [G, p3, cz, ...], see _kernels)"""
    out = np.empty((u.size, 2))
    xs, zs = (0.0, 0.0) if x0 is None else (float(x0[0]), float(x0[1]))
    K.qs_simulate(kind, np.ascontiguousarray(q, dtype=float), u, xs, zs, out)
    return out[:, 0]
