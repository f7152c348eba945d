"""Hysteresis families behind one interface (:class:`HysteresisModel`).

* :class:`HysteresisFriction` - the paper's z-model (Eq. (3)), x [m] -> beta0*z [N], exact per
  increment (METHOD §1.3 P2); :func:`z_closed_form` is the P2 formula itself.
* :class:`BoucWen` - Bouc-Wen z-model, y [m] -> z [N]; :func:`simulate_oscillator` runs the
  Noel-Schoukens benchmark oscillator (force [N] -> displacement [m]).
* :class:`PrandtlIshlinskii` - play-operator superposition with its analytic inverse, least-squares
  fits (:func:`fit_prandtl_ishlinskii`, :func:`fit_direct_inverse`) and the compiled single-sample
  update :func:`pi_step` for controller kernels.
"""

from .base import HysteresisModel
from .bouc_wen import (BoucWen, BoucWenOscillatorParams, BoucWenParams, simulate_oscillator,
                       simulate_oscillator_states)
from .hfm import HFMParams, HysteresisFriction, z_closed_form
from .prandtl_ishlinskii import (PIParams, PrandtlIshlinskii, check_input_play, default_thresholds,
                                 fit_direct_inverse, fit_prandtl_ishlinskii, pi_step, play_outputs)

__all__ = [
    "HysteresisModel",
    "HFMParams",
    "HysteresisFriction",
    "z_closed_form",
    "BoucWenParams",
    "BoucWen",
    "BoucWenOscillatorParams",
    "simulate_oscillator",
    "simulate_oscillator_states",
    "PIParams",
    "PrandtlIshlinskii",
    "check_input_play",
    "pi_step",
    "default_thresholds",
    "play_outputs",
    "fit_prandtl_ishlinskii",
    "fit_direct_inverse",
]
