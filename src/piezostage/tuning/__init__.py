"""Design by simulation, above the simulator: measured robustness of a controller over plant
deviations and uncertainty sets (:mod:`.robustness`).

* :func:`deviation_cases`, :data:`STANDARD_CASES`: named deviations (mass x2, stiffness x0.7 / x1.3);
* :func:`design_aismc` (``ps.design_aismc``): the AISMC design, with ``uncertainty=`` the scenario-based
  :func:`robust_aismc` (candidates simulated on perturbed plants, best worst case) and its
  :class:`RobustDesignReport` (:func:`robustness_report` measures any design the same way);
* :func:`uncertainty_study`, :data:`DEFAULT_UNCERTAINTY`: N draws of an uncertainty set (median, worst, trips).
"""

from .aismc import RobustDesignReport, design_aismc, robust_aismc, robustness_report
from .robustness import (
    DEFAULT_UNCERTAINTY,
    STANDARD_CASES,
    CaseResult,
    StudySummary,
    as_uncertainty,
    deviation_cases,
    uncertainty_study,
)

__all__ = ["design_aismc", "robust_aismc", "robustness_report", "RobustDesignReport", "DEFAULT_UNCERTAINTY", "STANDARD_CASES", "CaseResult", "StudySummary", "as_uncertainty",
           "deviation_cases", "uncertainty_study"]
