"""Learning feedforward for periodic motion (issue 12): trial-based iterative learning control on
top of any closed loop.

* :func:`learn` runs trials on any object with ``run_trial(values, cycles=, unit="m") -> record``
  (:class:`TwinTrials` on the digital twin, :class:`piezostage.deploy.pi.PIStage` on a PI
  controller) and returns a :class:`LearningResult` with the learned :class:`Feedforward` (one
  period, added to the reference from t = 0; ``simulate(..., feedforward=FF)``) and the per-trial table;
* :class:`ILC` / :class:`ILCOptions`: the learning law (model inverse or phase lead, zero-phase
  Q-filter, learning gain, known sensor lag), with the model's convergence figure ``rho``;
* :func:`closed_loop_response`: the loop's reference-to-reading response from its linearisation;
* :func:`settling_periods`: how many periods a trial lets the loop settle from rest before it learns;
* :func:`design_repetitive` / :func:`repetitive_rho`: the online repetitive stage's convergence figure
  on the linearised loop and the lead that minimises it (:mod:`piezostage.controllers.repetitive`).
"""

from .feedforward import Feedforward, load_feedforward
from .ilc import ILC, METHODS, MODEL_UPDATES, ILCOptions, LearningResult, closed_loop_response, learn, settling_periods
from .periodic import reference_period
from .repetitive import design_repetitive, repetitive_response, repetitive_rho
from .trials import TwinRecord, TwinTrials

__all__ = ["learn", "ILC", "ILCOptions", "LearningResult", "METHODS", "MODEL_UPDATES", "closed_loop_response",
           "settling_periods", "reference_period",
           "Feedforward", "load_feedforward", "TwinTrials", "TwinRecord", "design_repetitive", "repetitive_response",
           "repetitive_rho"]
