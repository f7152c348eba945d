"""Dispatch of the built-in controller kernels by an integer kind.

The fused simulation loop is compiled once for *all* built-in controllers and cached on disk: it
receives an integer ``kind`` and calls the matching kernel through :func:`step_builtin`. (A loop that
receives the kernel itself as a first-class function argument cannot use numba's on-disk cache: the
function's type differs in every process.) Kernels that are not registered here still run, through
an uncached compile of the same loop (see ``simulation._kernels``).
"""

from __future__ import annotations

import numba as nb

from .aismc import aismc_step
from .openloop import openloop_step
from .pid import pid_step
from .smc import smc_pi_step, smc_step

__all__ = ["builtin_kind", "step_builtin"]

_KINDS = {openloop_step: 0, pid_step: 1, aismc_step: 2, smc_step: 3, smc_pi_step: 4}


def builtin_kind(step) -> int:
    """the registered kind of a kernel, or -1 for a kernel that is not built in"""
    return _KINDS.get(step, -1)


@nb.njit(cache=True, inline="always")
def step_builtin(kind, p, s, y, r, r_dot, r_ddot):
    """call the built-in controller kernel number ``kind`` (see ``_KINDS``)"""
    if kind == 2:
        return aismc_step(p, s, y, r, r_dot, r_ddot)
    if kind == 1:
        return pid_step(p, s, y, r, r_dot, r_ddot)
    if kind == 3:
        return smc_step(p, s, y, r, r_dot, r_ddot)
    if kind == 4:
        return smc_pi_step(p, s, y, r, r_dot, r_ddot)
    return openloop_step(p, s, y, r, r_dot, r_ddot)
