"""Stage dynamics (seed Eqs. (1)-(6)), hysteresis families and the digital twin."""

from .params import PARAM_UNITS, StageParams
from .hysteresis import (BoucWen, BoucWenOscillatorParams, BoucWenParams, HFMParams, HysteresisFriction,
                         HysteresisModel, PIParams, PrandtlIshlinskii, fit_direct_inverse, fit_prandtl_ishlinskii,
                         simulate_oscillator, z_closed_form)
from .statics import reachable_band, static_displacement
from .twin import AXES, REPORTED_IDENTIFICATION_SETS, Mismatch, Realism, Stage, digital_twin

__all__ = ["StageParams", "PARAM_UNITS", "Stage", "Realism", "Mismatch", "digital_twin", "AXES",
           "REPORTED_IDENTIFICATION_SETS", "HysteresisModel", "HFMParams", "HysteresisFriction", "z_closed_form",
           "BoucWenParams", "BoucWen", "BoucWenOscillatorParams", "simulate_oscillator", "PIParams",
           "PrandtlIshlinskii", "fit_prandtl_ishlinskii", "fit_direct_inverse", "reachable_band", "static_displacement"]
