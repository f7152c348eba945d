"""Stage dynamics (seed Eqs. (1)-(6)), hysteresis families and the digital twin."""

from .params import PARAM_UNITS, StageParams
from .twin import AXES, REPORTED_IDENTIFICATION_SETS, Mismatch, Realism, Stage, digital_twin

__all__ = ["StageParams", "PARAM_UNITS", "Stage", "Realism", "Mismatch", "digital_twin", "AXES",
           "REPORTED_IDENTIFICATION_SETS"]
