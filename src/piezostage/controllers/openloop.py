"""Open-loop 'controller': outputs the reference sample as the DAC voltage (for excitations)."""

from __future__ import annotations

import numba as nb
import numpy as np

from .base import KernelBundle, KernelController

__all__ = ["OpenLoop"]


@nb.njit(cache=True)
def openloop_step(p, s, y, r, r_dot, r_ddot):
    """u = r: the 'reference' is the voltage to apply [V]"""
    return r


class OpenLoop(KernelController):
    """Apply the reference column as the voltage (used for open-loop excitation)."""

    kind = "open-loop"

    def __init__(self, dt: float):
        super().__init__(KernelBundle(openloop_step, np.zeros(1), np.zeros(1), {}), dt)
