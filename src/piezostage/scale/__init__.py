"""Monte Carlo robustness studies and tuning sweeps, in this process, a process pool or on Dask.

* :class:`Uncertainty` / :class:`Spread`: relative spreads of StageParams fields (normal, truncated
  so that parameters stay physical, or uniform);
* :func:`monte_carlo`: one controller on N true plants drawn around the nominal model ->
  :class:`MonteCarloResult` (per-draw parameters, e_rms / e_max [per mille, nm], saturation,
  status; summary statistics, worst case, CSV/JSON);
* :func:`sweep`: a grid of design options or gains (``design(**point) -> controller``, e.g.
  :class:`piezostage.tuning.Designer`), each point over the same draws -> :class:`SweepResult`.

Draw b's plant and sensor noise depend on (seed, b) only: results do not depend on the chunking,
the backend or the number of workers. With ``out=`` every completed chunk is written atomically and
``resume=True`` continues an interrupted study. Dask is imported only for a Dask backend.
"""

from .montecarlo import MonteCarloResult, monte_carlo
from .sweep import SweepResult, grid_points, sweep
from .uncertainty import (
           DISTRIBUTIONS,
           MIN_FACTOR,
           UNCERTAIN_FIELDS,
           Spread,
           Uncertainty,
)

__all__ = ["Uncertainty", "Spread", "UNCERTAIN_FIELDS", "DISTRIBUTIONS", "MIN_FACTOR", "monte_carlo",
           "MonteCarloResult", "sweep", "SweepResult", "grid_points"]
