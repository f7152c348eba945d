"""Frequency-domain analysis: how control engineers look at a stage and its loop (issue 13).

* :func:`linearize` -> :class:`LinearPlant`: the stage models linearised about an operating point,
  as python-control systems (``.statespace()`` continuous with a Pade dead time,
  ``.to_discrete(fs)`` exact with zero-order hold and dead time);
* :func:`linearize_controller` -> :class:`LinearController`: any controller's kernel about the
  loop's equilibrium, as a discrete system (r, y) -> u;
* :func:`estimate_frf` -> :class:`FRF` (per-period exact, Welch H1, local polynomial method) and
  :func:`find_resonances` (second-order fits around the peaks);
* :func:`loop_analysis` -> :class:`LoopAnalysis` (L, S, T, :class:`Margins`, stability) from the
  linearisation, and :func:`loop_experiment` / :func:`loop_measurement` -> :class:`LoopMeasurement`, the
  loop measured by a multisine injection (run on the twin or on hardware by
  :func:`piezostage.deploy.measure_loop`);
* :func:`loop_margins`: gain, phase and modulus margins and bandwidths of any loop-gain response;
* :func:`design_notch` / :func:`design_inverse_notch` -> :class:`Notch` (pre-warped Tustin
  biquads), :func:`notches_for` (automatic, from an FRF's resonances or a model's modes) and
  :func:`apply_notch` (into a controller's gains).
"""

from .controllers import LinearController, linearize_controller
from .frf import FRF, estimate_frf, periodic_spectra
from .linearize import LinearPlant, linearize, zoh_discretize
from .loop import LoopAnalysis, loop_analysis, loop_plant
from .margins import Margins, loop_margins
from .measure import InjectedController, LoopExperiment, LoopMeasurement, loop_experiment, loop_measurement
from .modal import Resonance, find_resonances, fit_mode
from .notch import Notch, apply_notch, design_inverse_notch, design_notch, notches_for

__all__ = ["LinearPlant", "linearize", "zoh_discretize", "LinearController", "linearize_controller", "FRF",
           "estimate_frf", "periodic_spectra", "Resonance", "find_resonances", "fit_mode", "Margins", "loop_margins",
           "LoopAnalysis", "loop_analysis", "loop_plant", "LoopMeasurement", "LoopExperiment", "loop_experiment",
           "loop_measurement", "InjectedController",
           "Notch", "design_notch", "design_inverse_notch", "notches_for", "apply_notch"]
