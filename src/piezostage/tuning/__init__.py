"""Design by simulation, above the simulator: measured robustness of a controller over plant
deviations and uncertainty sets (:mod:`.robustness`).

* :func:`deviation_cases`, :data:`STANDARD_CASES`: named deviations (mass x2, stiffness x0.7 / x1.3);
* :func:`uncertainty_study`, :data:`DEFAULT_UNCERTAINTY`: N draws of an uncertainty set (median, worst, trips).
"""

from .robustness import (
    DEFAULT_UNCERTAINTY,
    STANDARD_CASES,
    CaseResult,
    StudySummary,
    as_uncertainty,
    deviation_cases,
    uncertainty_study,
)

__all__ = ["DEFAULT_UNCERTAINTY", "STANDARD_CASES", "CaseResult", "StudySummary", "as_uncertainty",
           "deviation_cases", "uncertainty_study"]
