"""A pickled controller keeps its built-in kernel in another process (a Dask worker, a process pool).

numba pickles a dispatcher by value: without the bundle's by-reference pickling a fresh process got a
new dispatcher, which the cached compiled loops do not know, and compiled an uncached loop for every
study (1-2 minutes per worker)."""

import pickle
import subprocess
import sys

import cloudpickle
import numpy as np

import piezostage as ps
from piezostage.controllers.base import KernelBundle
from piezostage.controllers.registry import builtin_kind
from runenv import python_env

_CHECK = """
import pickle, sys
import numpy as np
from piezostage.controllers.registry import builtin_kind
c = pickle.loads(sys.stdin.buffer.read())
b = c.kernel
print(builtin_kind(b.step), b.params.flags.writeable, np.asarray(b.params).sum())
"""


def _in_fresh_process(blob: bytes) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _CHECK], input=blob, capture_output=True, env=python_env(),
                         check=True)
    return out.stdout.decode().split()


def test_a_built_in_kernel_comes_back_as_the_same_kernel_in_a_fresh_process(twin):
    for ctrl in (ps.AISMC(ps.design_aismc(twin, fs=10_000.0, auto=False)), ps.PID(ps.design_pid(twin, fs=10_000.0))):
        kind = builtin_kind(ctrl.kernel.step)
        assert kind > 0
        for dumps in (pickle.dumps, cloudpickle.dumps):       # Dask tries pickle, then cloudpickle
            got = _in_fresh_process(dumps(ctrl))
            assert got[0] == str(kind), (type(ctrl).__name__, dumps.__module__, got)
            assert got[1] == "False"                             # still read-only
            assert float(got[2]) == float(np.asarray(ctrl.kernel.params).sum())


def test_a_kernel_its_module_does_not_hold_goes_by_value():
    import numba

    @numba.njit
    def local_step(p, s, y, r, r_dot, r_ddot):
        return p[0] * (r - y)

    b = KernelBundle(local_step, np.array([2.0]), np.zeros(1), {})
    b2 = cloudpickle.loads(cloudpickle.dumps(b))
    assert b2.step.py_func(b2.params, None, 1.0, 1.5, 0.0, 0.0) == 1.0
    assert builtin_kind(b2.step) == -1
    # a module-level built-in within the same process is the very object
    pid = pickle.loads(pickle.dumps(ps.PID(ps.design_pid(ps.digital_twin(), fs=10_000.0)).kernel))
    assert builtin_kind(pid.step) == 2
