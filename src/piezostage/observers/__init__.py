"""Observers: velocity from position-only measurement (high-gain observer, Levant's differentiator)
and the dual observer of the friction state z (METHOD §2). The compiled updates in ``_kernels``
are inlined into the controller kernels; the classes here are thin wrappers for standalone use."""

from .dual import DualObserver, lyapunov_derivative, lyapunov_function
from .hgo import HGO, hgo_noise_rms
from .levant import LevantDifferentiator

__all__ = ["HGO", "LevantDifferentiator", "DualObserver", "hgo_noise_rms", "lyapunov_function",
           "lyapunov_derivative"]
