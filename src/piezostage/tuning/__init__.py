"""Design by simulation, above the simulator and scale/: the designs that run the simulator, and the
measured robustness of a controller over plant deviations and uncertainty sets (:mod:`.robustness`).

* :func:`family` / :func:`families` (:mod:`.designs`): a registered controller family with tuning's
  design in place of its rule design where tuning provides one (:func:`provide`); :class:`Designer`
  (the ``point -> controller`` of a sweep);
* :func:`design_smc_pi` (``ps.design_smc_pi``) and :func:`pi_record`: B3 with its open-loop 1 Hz
  record made by simulation (:mod:`.baselines`);
* :func:`deviation_cases`, :data:`STANDARD_CASES`: named deviations (mass x2, stiffness x0.7 / x1.3);
* :func:`design_aismc` (``ps.design_aismc``): the AISMC design, its bandwidth chosen by simulation
  (:func:`loop_check`), with ``uncertainty=`` the scenario-based
  :func:`robust_aismc` (candidates simulated on perturbed plants, best worst case) and its
  :class:`RobustDesignReport` (:func:`robustness_report` measures any design the same way);
* :func:`uncertainty_study`, :data:`DEFAULT_UNCERTAINTY`: N draws of an uncertainty set (median, worst, trips).
"""

from .aismc import RobustDesignReport, design_aismc, loop_check, robust_aismc, robustness_report
from .baselines import design_smc_pi, pi_record
from .designs import Designer, families, family, provide
from .robustness import (
    DEFAULT_UNCERTAINTY,
    STANDARD_CASES,
    CaseResult,
    StudySummary,
    as_uncertainty,
    deviation_cases,
    uncertainty_study,
)

__all__ = ["design_aismc", "design_smc_pi", "pi_record", "loop_check", "family", "families", "provide", "Designer",
           "robust_aismc", "robustness_report", "RobustDesignReport", "DEFAULT_UNCERTAINTY", "STANDARD_CASES", "CaseResult", "StudySummary", "as_uncertainty",
           "deviation_cases", "uncertainty_study"]
