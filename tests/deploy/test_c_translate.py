"""The Python -> C translation of kernels (controllers._translate): what it supports is bit-identical to numba,
what it does not support is an error naming the construct and its line (never wrong C)."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess

import numba as nb
import numpy as np
import pytest

from piezostage.controllers import registry
from piezostage.controllers._common import clip
from piezostage.controllers.base import KernelBundle, KernelController
from piezostage.controllers.layout import Layout
from piezostage.deploy import KernelTranslationError, c_source, load_c
from piezostage.controllers._translate import translate_kernel

ZP = Layout("DT GAIN LO HI N", c_prefix="P_", tail="W", bind=globals())
ZS = Layout("ACC CNT LAST SWAP:2", c_prefix="S_", tail="HIST", bind=globals())
SCALE = 0.75          # a module float constant, frozen into the kernel
N_ITER = 3            # a module int constant


@nb.njit(cache=False, inline="always")
def _pair(a, b, scale=2.0):
    """a tuple result -> out-pointers; a default argument"""
    return a * scale, b - a


@nb.njit(cache=False)
def _weighted(w, x, n):
    """an array argument with its length (w.shape[0], len()) and a nested helper call"""
    acc = 0.0
    for i in range(w.shape[0]):
        acc += w[i] * x
    if len(w) != n:
        acc = -1.0
    return clip(acc, -1e3, 1e3)


@nb.njit(cache=False)
def _bump(s, i0, v):
    s[i0] += v
    s[i0 + 1] -= v / 2.0


@nb.njit(cache=False)
def zoo_step(p, s, y, r, r_dot, r_ddot):
    """every construct the translation supports, in one kernel"""
    if not (math.isfinite(y) and math.isfinite(r)):
        return s[_LAST]
    n = int(p[_N])
    k = 0
    total = 0.0
    for i in range(0, 7, 2):                         # range with a step
        if i == 4:
            continue
        total += i * p[_GAIN]                        # int * float
    while True:
        k += 1
        if k >= N_ITER or total > 1e9:
            break
    e = r - y
    a, b = _pair(e, y)                               # tuple result
    c, d = _pair(b, a, scale=SCALE)                  # keyword argument
    lo, hi = p[_LO], p[_HI]
    ok = lo < e < hi                                 # chained comparison -> bool variable
    m = max(a, b, -c) if ok else min(d, 0.5 * e)     # Python's max/min order (NaN behaves the same)
    m2 = abs(-k) + float(n) / 3                      # int abs, true division of ints
    w = _weighted(p[_W:_W + n], e, n)                # a slice with its length
    u = p[_GAIN] * (e + 0.1 * m) + 1e-3 * m2 + 1e-6 * w + 1e-9 * total
    u *= 1.0 + 0.0 * math.tanh(e)
    u -= 0.0 * math.sqrt(abs(e)) - 0.0 * math.exp(-abs(e)) + 0.0 * math.log(1.0 + abs(e))
    u /= 1.0
    cnt = s[_CNT]
    s[_CNT] = cnt + 1.0
    s[_SWAP], s[_SWAP + 1] = s[_SWAP + 1], s[_SWAP]  # tuple swap through temporaries
    _bump(s, _SWAP, 1e-3 * e)
    q = math.floor(cnt / 4.0)                        # math.floor is an int
    if (q > 2 and not ok) or (k != N_ITER):          # and/or/not in a condition
        u += 0.0
    s[_ACC] += -e * p[_DT] + (1.0 if q >= 3 else -2) * 0.0
    s[_HIST] = e * math.pi
    u = clip(u, 0.0, 7.5)
    s[_LAST] = u
    return u


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class ZooGains:
    fs: float = 10000.0
    gain: float = 2e5
    weights: tuple = (0.5, -0.25, 0.125)

    def to_dict(self) -> dict:
        return {"fs": self.fs, "gain": self.gain, "weights": list(self.weights)}

    @classmethod
    def from_dict(cls, d):
        return cls(**{**d, "weights": tuple(d["weights"])})

    def pack(self):
        p = np.zeros(ZP.size + len(self.weights))
        p[_DT], p[_GAIN], p[_LO], p[_HI], p[_N] = 1.0 / self.fs, self.gain, -2e-6, 2e-6, len(self.weights)
        p[_W:] = self.weights
        return p


class Zoo(KernelController):
    def __init__(self, gains: ZooGains):
        self.gains = gains
        s0 = np.zeros(ZS.size + 1)
        s0[_SWAP] = 1.0
        super().__init__(KernelBundle(zoo_step, gains.pack(), s0, {"acc": _ACC, "count": _CNT}), 1.0 / gains.fs)


ZOO = registry.ControllerFamily(name="zoo-test", label="translation zoo", gains=ZooGains, controller=Zoo,
                                kernel=zoo_step, params=ZP, state=ZS, monitors={"acc": _ACC, "count": _CNT})


def test_every_supported_construct_is_bit_identical(tmp_path, c_compiler):
    with registry.registered(ZOO):
        ctrl = Zoo(ZooGains())
        _, c_text = c_source(ctrl, "zoo")
        c = load_c(ctrl, "zoo", build_dir=tmp_path, cc=c_compiler)
    rng = np.random.default_rng(3)
    n = 3000
    y = rng.normal(0, 3e-6, n)
    r = rng.normal(0, 3e-6, n)
    y[[5, 77, 1200]] = [np.nan, np.inf, -np.inf]
    r[999] = np.nan
    y[2000:2010] = -1e-3                                # far off: the output saturates
    u_py = np.array([ctrl.step(y[k], r[k]) for k in range(n)])
    u_c, mon = c.run(y, r)
    np.testing.assert_array_equal(u_c, u_py)
    np.testing.assert_array_equal(c.state, ctrl.state)
    assert np.any(u_py == 7.5) and np.any(u_py == 0.0) and np.any((u_py > 0) & (u_py < 7.5))
    # what the translation did, in the C text
    assert "static inline void pair(double a, double b, double scale, double *ret0, double *ret1)" in c_text
    assert "pair(b, a, 0.75, &c, &d);" in c_text                   # keyword argument, frozen module constant
    assert "pair(e, y, 2.0, &a, &b);" in c_text                    # default argument
    assert "weighted(&p[P_W], n, e, n)" in c_text                  # slice -> pointer and length
    assert "for (long long i = 0; i < w_n; ++i)" in c_text
    assert "for (long long i = 0; i < 7; i += 2)" in c_text
    assert "(double)i * p[P_GAIN]" in c_text                         # explicit int -> double, as numba
    assert "ps_fmax(ps_fmax(a, b), -c)" in c_text and "ps_fmin(d, 0.5 * e)" in c_text
    assert "(double)ps_labs(-k) + (double)n / 3.0" in c_text
    assert "lo < e && e < hi" in c_text
    assert "long long q = (long long)floor(cnt / 4.0);" in c_text
    assert "k >= 3" in c_text and "(q > 2 && !ok) || k != 3" in c_text  # N_ITER frozen
    assert "3.141592653589793" in c_text
    assert re.search(r"const double tmp\w* = s\[S_SWAP \+ 1\];", c_text)
    assert "P_W = 5  /* variable-length data from here */" in c_text and "S_SWAP = 3,  /* 2 slots */" in c_text


# ------------------------------------------------------------------------------------------------
# unsupported constructs: a clear error at export time, naming the construct and the line
# ------------------------------------------------------------------------------------------------
GLOBAL_ARRAY = np.ones(3)


def plain_python(x):
    return x


@nb.njit(cache=False)
def k_pow(p, s, y, r, r_dot, r_ddot):
    return y ** 2


@nb.njit(cache=False)
def k_try(p, s, y, r, r_dot, r_ddot):
    try:
        return y
    except ValueError:
        return r


@nb.njit(cache=False)
def k_list(p, s, y, r, r_dot, r_ddot):
    v = [y, r]
    return v[0]


@nb.njit(cache=False)
def k_call(p, s, y, r, r_dot, r_ddot):
    return plain_python(y)


@nb.njit(cache=False)
def k_mod(p, s, y, r, r_dot, r_ddot):
    return y % 2.0


@nb.njit(cache=False)
def k_while_else(p, s, y, r, r_dot, r_ddot):
    while y > 0.0:
        y -= 1.0
    else:
        y = 0.0
    return y


@nb.njit(cache=False)
def k_global_array(p, s, y, r, r_dot, r_ddot):
    return GLOBAL_ARRAY[0] * y


@nb.njit(cache=False)
def k_loop_var_after(p, s, y, r, r_dot, r_ddot):
    for i in range(3):
        y += 1.0
    return y + i


@nb.njit(cache=False)
def k_writes_p(p, s, y, r, r_dot, r_ddot):
    p[0] = y
    return y


@nb.njit(cache=False)
def k_value_or(p, s, y, r, r_dot, r_ddot):
    return y or r


@nb.njit(cache=False)
def k_negative_index(p, s, y, r, r_dot, r_ddot):
    return s[-1]


@nb.njit(cache=False)
def k_string(p, s, y, r, r_dot, r_ddot):
    label = "x"
    return y


def _line_of(fn, text):
    import inspect

    lines, first = inspect.getsourcelines(fn.py_func)
    return first + next(i for i, ln in enumerate(lines) if text in ln)


@pytest.mark.parametrize("kernel, construct, line_text", [
    (k_pow, "'**'", "y ** 2"),
    (k_try, "try/except", "try:"),
    (k_list, "a list", "v = [y, r]"),
    (k_call, "'plain_python'", "plain_python(y)"),
    (k_mod, "'%'", "y % 2.0"),
    (k_while_else, "'while ... else'", "while y > 0.0"),
    (k_global_array, "the global array 'GLOBAL_ARRAY'", "GLOBAL_ARRAY[0]"),
    (k_loop_var_after, "loop variable 'i'", "return y + i"),
    (k_writes_p, "writes its parameter vector", "p[0] = y"),
    (k_value_or, "'and'/'or' of numbers used as a value", "return y or r"),
    (k_negative_index, "negative index", "s[-1]"),
    (k_string, "the constant 'x'", 'label = "x"'),
])
def test_unsupported_construct_names_itself_and_its_line(kernel, construct, line_text):
    with pytest.raises(KernelTranslationError) as info:
        translate_kernel(kernel, layouts=(), name="x")
    msg = str(info.value)
    assert construct in msg, msg
    assert f"line {_line_of(kernel, line_text)}" in msg and "test_c_translate.py" in msg, msg
    assert kernel.__name__ in msg


def test_export_of_a_family_with_an_unsupported_kernel_fails_at_export(tmp_path):
    """the error comes from export_c (the user's call), before any file is written"""
    bad = dataclasses.replace(ZOO, name="zoo-pow", kernel=k_pow, gains=_PowGains, controller=_Pow)
    with registry.registered(bad):
        from piezostage.deploy import export_c

        with pytest.raises(KernelTranslationError, match=r"'\*\*' .*line \d+"):
            export_c(_Pow(_PowGains()), tmp_path / "out")
    assert not (tmp_path / "out").exists()


@dataclasses.dataclass(frozen=True)
class _PowGains(ZooGains):
    pass


class _Pow(Zoo):
    def __init__(self, gains):
        KernelController.__init__(self, KernelBundle(k_pow, gains.pack(), np.zeros(ZS.size + 1), {}), 1.0 / gains.fs)
        self.gains = gains


def test_translate_functions_modulo_and_tuple_locals(tmp_path, c_compiler):
    """translate_functions: Python's integer % (sign of the divisor) and a helper's tuple result bound to one name
    and read by index, compiled and compared with numba"""
    import ctypes

    import numba as nb

    from piezostage.controllers._translate import translate_functions

    @nb.njit
    def _pair(a, b):
        return a % b, a * 0.5

    @nb.njit
    def _use(a, b):
        t = _pair(a, b)
        return t[0] + t[1]

    text, names = translate_functions([(_use, ("int", "int"))])
    assert "ps_lmod" in text and names == {"_use": "use"}
    src = tmp_path / "m.c"
    src.write_text("#include <math.h>\n" + text.replace("static inline double use(", "double use(") + "\n")
    lib = tmp_path / "libm_test.so"
    subprocess.run([c_compiler, "-O2", "-std=c99", "-Wall", "-Werror", "-fPIC", "-shared", str(src), "-o", str(lib)],
                   check=True)
    use = ctypes.CDLL(str(lib)).use
    use.restype, use.argtypes = ctypes.c_double, [ctypes.c_longlong, ctypes.c_longlong]
    for a, b in ((7, 3), (-7, 3), (7, -3), (-7, -3), (0, 5), (6, 3)):
        assert use(a, b) == _use(a, b), (a, b)
