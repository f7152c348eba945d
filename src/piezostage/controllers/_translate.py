"""Translate a numba controller kernel, and every compiled helper it calls, from its own Python source to C99.

The kernels are straight-line scalar code over two float64 arrays (``p`` packed parameters, ``s``
state): the translation walks the Python AST of the kernel (``inspect.getsource``) and of each
``numba.njit`` helper it calls (observers, ``controllers._common``, the Prandtl-Ishlinskii operator,
...), infers the scalar types as numba does (bool < int64 < float64, unified over every assignment)
and writes the same operations in the same order and association, so that compiled with
``-ffp-contract=off`` the C computes the same IEEE-754 doubles as the numba kernel.

What maps to what:

* ``p[_DT]`` -> ``p[P_DT]``: an index constant bound by a :class:`~piezostage.controllers.layout.Layout`
  becomes its C enum name; any other int / float module constant becomes its literal value;
* int -> ``long long`` (64 bits on every target, as numba's int64), float -> ``double``, bool -> ``int``;
  a mixed int/float operation converts the int explicitly (``(double)k + 1.0``), as numba does;
  ``a / b`` is always a double division;
* ``x if c else y`` -> ``c ? x : y``; ``a < b < c`` -> ``a < b && b < c``; ``and``/``or``/``not`` in
  conditions; ``abs``, ``min``, ``max`` (Python's order of comparison, so NaN behaves the same),
  ``int()`` (truncation), ``float()``, ``math.sqrt/exp/log/sin/cos/tanh/...``, ``math.isfinite/isnan/isinf``;
* ``for i in range(...)``, ``while``, ``break``, ``continue``, ``if/elif/else``, ``return``;
* a helper ``f(s, i0, ...)`` -> ``static inline`` C function, arrays as pointers (``const`` unless the
  helper writes them), ``a.shape[0]`` / ``len(a)`` as an extra length argument, a slice argument
  ``p[lo:hi]`` as ``&p[lo]`` (and ``hi - lo``); a tuple result as out-pointers
  (``rd, rdd = ref_derivatives(...)`` -> ``ref_derivatives(..., &rd, &rdd)``);
* ``a % b`` of integers (Python's sign rule: the result has the sign of ``b``);
* a helper's tuple result bound to one name and read by constant index (``d = deriv(...)``,
  ``d[0]``) -> one C local per element, filled through out-pointers;
* comments of the Python source are carried into the C.

:func:`translate_kernel` translates a controller kernel ``step(p, s, y, r, r_dot, r_ddot)`` into
``NAME_step``; :func:`translate_functions` translates any compiled functions (the plant's kernels
for the plant FMU) into ``static`` C functions of the same names.

Anything else (``**``, ``//``, ``%`` of floats, exceptions, ``with``, comprehensions, lists, strings, attribute
access other than ``math.*`` and ``a.shape[0]``, calls of non-compiled functions, ...) raises
:class:`KernelTranslationError` naming the construct, the file and the line: never wrong C.
"""

from __future__ import annotations

import ast
import builtins
import inspect
import io
import math
import textwrap
import tokenize
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .layout import Layout
from ..errors import ParameterError

__all__ = ["KernelTranslationError", "translate_kernel", "translate_functions", "CKernel", "c_literal"]


class KernelTranslationError(ParameterError):
    """A controller kernel uses a Python construct the C export cannot translate (the message names it
    and its line)."""


# ------------------------------------------------------------------------------------------------
# types
# ------------------------------------------------------------------------------------------------
B, I, F, A = "bool", "int", "float", "array"  # scalar types ordered B < I < F; A = float64 array
_NUM = (B, I, F, None)  # None: a local not typed yet (refined by the next round of the fixed point)
_INT = (B, I, None)
_CTYPE = {B: "int", I: "long long", F: "double"}  # long long: 64 bits on every target, as int64
_RANK = {B: 0, I: 1, F: 2}


def _unify(a, b):
    if a is None:
        return b
    if b is None or a == b:
        return a
    if isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b):
        return tuple(_unify(x, y) for x, y in zip(a, b))
    if A in (a, b) or isinstance(a, tuple) or isinstance(b, tuple):
        return "conflict"
    return a if _RANK[a] >= _RANK[b] else b


# C precedence (higher binds tighter)
_P_ATOM, _P_UNARY, _P_MUL, _P_ADD, _P_REL, _P_EQ, _P_AND, _P_OR, _P_COND = 16, 15, 13, 12, 10, 9, 5, 4, 3

_BINOPS = {ast.Add: ("+", _P_ADD), ast.Sub: ("-", _P_ADD), ast.Mult: ("*", _P_MUL), ast.Div: ("/", _P_MUL)}
_CMPOPS = {ast.Lt: ("<", _P_REL), ast.LtE: ("<=", _P_REL), ast.Gt: (">", _P_REL), ast.GtE: (">=", _P_REL),
           ast.Eq: ("==", _P_EQ), ast.NotEq: ("!=", _P_EQ)}
_UNSUPPORTED_BINOP = {ast.Pow: "'**' (write the product out, e.g. x * x: numba and C must round the same way)",
                      ast.FloorDiv: "'//' (floor division)", ast.Mod: "'%' (modulo)",
                      ast.MatMult: "'@'", ast.LShift: "'<<'", ast.RShift: "'>>'", ast.BitOr: "'|'",
                      ast.BitXor: "'^'", ast.BitAnd: "'&'"}

#: Python / numpy callables -> (C function, result type or None = the argument's type)
_MATH = {}
for _n in ("sqrt", "exp", "log", "log10", "log1p", "expm1", "sin", "cos", "tan", "asin", "acos", "atan", "sinh",
           "cosh", "tanh", "asinh", "acosh", "atanh", "erf", "erfc", "fabs"):
    _MATH[getattr(math, _n)] = (_n, F)
for _n, _c in (("atan2", "atan2"), ("hypot", "hypot"), ("copysign", "copysign"), ("fmod", "fmod"), ("pow", "pow")):
    _MATH[getattr(math, _n)] = (_c, F)
for _n in ("isfinite", "isnan", "isinf"):
    _MATH[getattr(math, _n)] = (_n, B)
for _n, _c in (("floor", "floor"), ("ceil", "ceil"), ("trunc", "trunc")):
    _MATH[getattr(math, _n)] = (_c, "int-of")  # math.floor(x) is an int in Python and numba
for _n, _c in (("sqrt", "sqrt"), ("exp", "exp"), ("log", "log"), ("sin", "sin"), ("cos", "cos"), ("tan", "tan"),
               ("tanh", "tanh"), ("arctan", "atan"), ("arctan2", "atan2"), ("fabs", "fabs"), ("floor", "floor"),
               ("ceil", "ceil")):
    _MATH[getattr(np, _n)] = (_c, F)
for _n in ("isfinite", "isnan", "isinf"):
    _MATH[getattr(np, _n)] = (_n, B)
_MATH[np.abs] = ("abs", None)
_MATH[builtins.abs] = ("abs", None)
_MATH[builtins.min] = ("min", None)
_MATH[builtins.max] = ("max", None)
_MATH[builtins.int] = ("int", I)
_MATH[builtins.float] = ("float", F)
_MATH[builtins.bool] = ("bool", B)
_MATH[builtins.len] = ("len", I)
_CONSTANTS = {"pi": math.pi, "e": math.e, "tau": math.tau, "inf": math.inf, "nan": math.nan}

_C_RESERVED = frozenset("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary
acos acosh asin asinh atan atan2 atanh cbrt ceil copysign cos cosh erf erfc exp exp2 expm1 fabs fdim floor fma fmax
fmin fmod frexp hypot ilogb ldexp lgamma llrint llround log log10 log1p log2 logb lrint lround modf nan nearbyint
nextafter nexttoward pow remainder remquo rint round scalbln scalbn sin sinh sqrt tan tanh tgamma trunc gamma j0 j1
jn y0 y1 yn isfinite isnan isinf isnormal signbit fpclassify NAN INFINITY HUGE_VAL st main""".split())


def c_literal(v: float) -> str:
    """the exact C literal of a double (shortest round-trip repr; NAN / INFINITY for non-finite values)"""
    v = float(v)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    text = repr(v)
    if "e" not in text and "." not in text and "n" not in text:
        text += ".0"
    return text


# ------------------------------------------------------------------------------------------------
# one Python function: source, AST, comments
# ------------------------------------------------------------------------------------------------
class _Source:
    def __init__(self, dispatcher):
        py = getattr(dispatcher, "py_func", None)
        if py is None:
            raise KernelTranslationError(f"{dispatcher!r} is not a numba.njit function")
        self.dispatcher = dispatcher
        self.py = py
        self.name = py.__name__
        try:
            lines, first = inspect.getsourcelines(py)
        except (OSError, TypeError) as exc:
            raise KernelTranslationError(f"cannot read the Python source of kernel {self.name!r} ({exc}); the C "
                                         "export translates the source") from None
        self.file = inspect.getsourcefile(py) or "<unknown>"
        self.first = first
        self.lines = lines
        src = textwrap.dedent("".join(lines))
        tree = ast.parse(src)
        ast.increment_lineno(tree, first - 1)
        fdef = tree.body[0]
        if not isinstance(fdef, ast.FunctionDef):
            raise KernelTranslationError(f"kernel {self.name!r} is not a plain function definition")
        self.tree = fdef
        self.comments = {}
        try:
            for tok in tokenize.generate_tokens(io.StringIO(src).readline):
                if tok.type == tokenize.COMMENT:
                    text = tok.string.lstrip("#").strip()
                    if text and not text.startswith("noqa") and not text.startswith("type:"):
                        self.comments[tok.start[0] + first - 1] = text
        except (tokenize.TokenError, IndentationError):  # pragma: no cover - source parsed above
            pass
        self.globals = dict(py.__globals__)
        try:
            self.globals.update(inspect.getclosurevars(py).nonlocals)
        except (TypeError, ValueError):  # pragma: no cover
            pass
        self.module = py.__module__

    def where(self, node) -> str:
        line = getattr(node, "lineno", self.first)
        try:
            text = self.lines[line - self.first].strip()
        except IndexError:  # pragma: no cover
            text = ""
        return f"{_short(self.file)}, line {line}, in {self.name}: `{text}`"


def _short(path: str) -> str:
    p = Path(path)
    parts = p.parts
    if "piezostage" in parts:
        return "/".join(parts[len(parts) - 1 - parts[::-1].index("piezostage"):])
    return str(p)


# ------------------------------------------------------------------------------------------------
# one specialisation (function x argument types) and its analysis
# ------------------------------------------------------------------------------------------------
@dataclass(eq=False)
class _Spec:
    src: _Source
    argtypes: tuple
    cname: str = ""
    vars: dict = field(default_factory=dict)
    ret: object = None
    has_return_value: bool = False
    writes: set = field(default_factory=set)
    needs_len: set = field(default_factory=set)
    done: bool = False

    @property
    def params(self) -> list:
        return [a.arg for a in self.src.tree.args.args]


class _Translator:
    def __init__(self, kernel, layouts):
        self.layouts = list(layouts)
        self.specs = {}
        self.sources = {}
        self.order = []          # emitted helpers, callees first
        self.used_layouts = []
        self.intrinsics = set()
        self.cnames = set()
        self.kernel = self._source(kernel)

    # -- errors ---------------------------------------------------------------------------------
    def fail(self, src: _Source, node, what: str):
        raise KernelTranslationError(f"cannot export kernel {self.kernel.name!r} to C: {what} ({src.where(node)}) "
                                     "is not supported by the C translation; keep kernels to scalar float/int code, "
                                     "if/for range/while, calls of numba.njit helpers and math functions")

    def _source(self, dispatcher) -> _Source:
        key = id(getattr(dispatcher, "py_func", dispatcher))
        if key not in self.sources:
            self.sources[key] = _Source(dispatcher)
        return self.sources[key]

    # -- globals ----------------------------------------------------------------------------------
    def _global(self, src: _Source, name: str, node):
        if name in src.globals:
            return src.globals[name]
        if hasattr(builtins, name):
            return getattr(builtins, name)
        self.fail(src, node, f"the name {name!r}, which is not defined")

    def _layout_name(self, src: _Source, name: str, value) -> str | None:
        """the C enum name of a layout constant, or None"""
        cands = list(self.layouts) + [v for v in src.globals.values() if isinstance(v, Layout)]
        for lay in cands:
            f = lay.field_of(name)
            if f is not None and lay.module == src.module and lay[f] == value:
                if lay not in self.used_layouts:
                    self.used_layouts.append(lay)
                return lay.c_name(f)
        return None

    def _resolve_callee(self, src: _Source, func, local_names):
        """(kind, object) of a call target: ("helper", dispatcher) or ("intrinsic", (cname, type))"""
        if isinstance(func, ast.Name):
            if func.id in local_names:
                self.fail(src, func, f"calling the local variable {func.id!r}")
            obj = self._global(src, func.id, func)
        elif isinstance(func, ast.Attribute):
            obj = self._static_attr(src, func)
        else:
            self.fail(src, func, "a call of a computed function")
        if callable(getattr(obj, "py_func", None)):
            return "helper", obj
        try:
            if obj in _MATH:
                return "intrinsic", _MATH[obj]
        except TypeError:
            pass
        if obj is builtins.range:
            self.fail(src, func, "range() outside a for loop header")
        label = ast.unparse(func)
        self.fail(src, func, f"a call of {label!r}, which is neither a numba.njit helper nor a supported math "
                             "function (math.sqrt/exp/log/sin/cos/tan/tanh/..., math.isfinite/isnan/isinf, abs, min, "
                             "max, int, float)")

    def _static_attr(self, src: _Source, node):
        """value of a module attribute chain such as math.sqrt or K.pi_step"""
        if isinstance(node, ast.Name):
            return self._global(src, node.id, node)
        if isinstance(node, ast.Attribute):
            base = self._static_attr(src, node.value)
            if not inspect.ismodule(base):
                self.fail(src, node, f"the attribute access {ast.unparse(node)!r}")
            try:
                return getattr(base, node.attr)
            except AttributeError:
                self.fail(src, node, f"{ast.unparse(node)!r}, which does not exist")
        self.fail(src, node, f"the expression {ast.unparse(node)!r} as a function")

    # -- specialisation and type inference --------------------------------------------------------
    def spec(self, dispatcher, argtypes: tuple) -> _Spec:
        src = self._source(dispatcher)
        key = (id(src.py), argtypes)
        if key in self.specs:
            sp = self.specs[key]
            if not sp.done:
                raise KernelTranslationError(f"cannot export kernel {self.kernel.name!r} to C: {src.name!r} calls "
                                             f"itself (recursion, {src.where(src.tree)})")
            return sp
        nparams = len(src.tree.args.args)
        a = src.tree.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.posonlyargs:
            self.fail(src, src.tree, "*args, **kwargs or keyword-only parameters")
        if len(argtypes) != nparams:  # pragma: no cover - the caller fills defaults
            raise KernelTranslationError(f"{src.name} takes {nparams} arguments, got {len(argtypes)}")
        sp = _Spec(src=src, argtypes=argtypes)
        self.specs[key] = sp
        params = dict(zip(sp.params, argtypes))
        types = dict(params)
        # every local (assigned anywhere) starts untyped: a read before its assignment in the text (in a
        # loop) is refined by the next round of the fixed point
        for node in ast.walk(src.tree):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store) and node.id not in types:
                types[node.id] = None
        for _ in range(20):
            before = dict(types)
            sp.ret = None
            sp.has_return_value = False
            self._infer_block(sp, src.tree.body, types)
            if types == before:
                break
        else:  # pragma: no cover
            self.fail(src, src.tree, "types that do not settle")
        for n, t in types.items():
            if t is None:
                self.fail(src, src.tree, f"the variable {n!r}, which is never given a value")
            if t == "conflict":
                self.fail(src, src.tree, f"the variable {n!r} holding both an array and a number")
        sp.vars = {n: t for n, t in types.items() if n not in params}
        for n, t in sp.vars.items():
            if t == A:
                self.fail(src, src.tree, f"a local array variable {n!r} (pass slices straight to a helper instead)")
        self._analyse_arrays(sp)
        sp.done = True
        return sp

    def _infer_block(self, sp, body, types):
        for st in body:
            self._infer_stmt(sp, st, types)

    def _assign_type(self, sp, name, t, types, node):
        if name in sp.params and types.get(name) == A:
            self.fail(sp.src, node, f"assigning to the array parameter {name!r}")
        new = _unify(types.get(name), t)
        types[name] = new

    def _infer_stmt(self, sp, st, types):
        src = sp.src
        if isinstance(st, ast.Assign):
            if len(st.targets) != 1:
                self.fail(src, st, "a chained assignment a = b = ...")
            tgt = st.targets[0]
            if isinstance(tgt, ast.Tuple):
                if isinstance(st.value, ast.Tuple):
                    if len(st.value.elts) != len(tgt.elts):
                        self.fail(src, st, "a tuple assignment of unequal lengths")
                    for t_, v_ in zip(tgt.elts, st.value.elts):
                        self._infer_target(sp, t_, self.typeof(sp, v_, types), types)
                    return
                if not isinstance(st.value, ast.Call):
                    self.fail(src, st, "a tuple assignment from something else than a helper's tuple result")
                rt = self.typeof(sp, st.value, types, want_tuple=True)
                if not isinstance(rt, tuple) or len(rt) != len(tgt.elts):
                    self.fail(src, st, "unpacking a result that is not a tuple of that length")
                for t_, ty in zip(tgt.elts, rt):
                    self._infer_target(sp, t_, ty, types)
                return
            if isinstance(tgt, ast.Name) and isinstance(st.value, ast.Call):
                rt = self.typeof(sp, st.value, types, want_tuple=True)
                if isinstance(rt, tuple):  # d = helper(...): a tuple local, read as d[0], d[1], ...
                    if tgt.id in sp.params:
                        self.fail(src, st, f"binding a tuple to the parameter {tgt.id!r}")
                    types[tgt.id] = _unify(types.get(tgt.id), rt)
                    return
            self._infer_target(sp, tgt, self.typeof(sp, st.value, types), types)
        elif isinstance(st, ast.AugAssign):
            if type(st.op) not in _BINOPS:
                self.fail(src, st, _UNSUPPORTED_BINOP.get(type(st.op), f"the operator {type(st.op).__name__}"))
            vt = self.typeof(sp, st.value, types)
            if isinstance(st.target, ast.Name):
                cur = types.get(st.target.id)
                if cur is None:
                    self.fail(src, st, f"{st.target.id!r} updated before it is assigned")
                res = F if isinstance(st.op, ast.Div) else _unify(_promote(cur), _promote(vt))
                self._assign_type(sp, st.target.id, res, types, st)
            else:
                self._infer_target(sp, st.target, vt, types)
        elif isinstance(st, ast.AnnAssign):
            if st.value is None:
                return
            self._infer_target(sp, st.target, self.typeof(sp, st.value, types), types)
        elif isinstance(st, ast.If):
            self.typeof(sp, st.test, types)
            self._infer_block(sp, st.body, types)
            self._infer_block(sp, st.orelse, types)
        elif isinstance(st, ast.While):
            if st.orelse:
                self.fail(src, st, "a 'while ... else'")
            self.typeof(sp, st.test, types)
            self._infer_block(sp, st.body, types)
        elif isinstance(st, ast.For):
            if st.orelse:
                self.fail(src, st, "a 'for ... else'")
            if not isinstance(st.target, ast.Name):
                self.fail(src, st, "a for loop with a tuple target")
            self._range_args(sp, st, types)
            self._assign_type(sp, st.target.id, I, types, st)
            self._infer_block(sp, st.body, types)
        elif isinstance(st, ast.Return):
            if st.value is None:
                rt = None
            else:
                if isinstance(st.value, ast.Tuple):
                    rt = tuple(_promote_b(self.typeof(sp, e, types)) for e in st.value.elts)
                else:
                    rt = self.typeof(sp, st.value, types)
                sp.has_return_value = True
            if rt is not None:
                if isinstance(rt, tuple) or isinstance(sp.ret, tuple):
                    if sp.ret is not None and (not isinstance(rt, tuple) or not isinstance(sp.ret, tuple)
                                               or len(rt) != len(sp.ret)):
                        self.fail(src, st, "returns of different shapes")
                    sp.ret = rt if sp.ret is None else tuple(_unify(a, b) for a, b in zip(sp.ret, rt))
                else:
                    if rt == A:
                        self.fail(src, st, "returning an array")
                    sp.ret = _unify(sp.ret, rt)
        elif isinstance(st, ast.Expr):
            if isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                return  # docstring
            if not isinstance(st.value, ast.Call):
                self.fail(src, st, "an expression statement without effect")
            self.typeof(sp, st.value, types, statement=True)
        elif isinstance(st, (ast.Pass, ast.Break, ast.Continue)):
            return
        else:
            self.fail(src, st, _stmt_name(st))

    def _infer_target(self, sp, tgt, t, types):
        src = sp.src
        if isinstance(tgt, ast.Name):
            if t == A:
                self.fail(src, tgt, f"binding an array (slice) to the name {tgt.id!r}")
            if isinstance(t, tuple):
                self.fail(src, tgt, "assigning a tuple to one name")
            self._assign_type(sp, tgt.id, t, types, tgt)
        elif isinstance(tgt, ast.Subscript):
            base = tgt.value
            if not (isinstance(base, ast.Name) and types.get(base.id) == A):
                self.fail(src, tgt, "an item assignment to something else than an array parameter")
            if isinstance(tgt.slice, ast.Slice):
                self.fail(src, tgt, "a slice assignment")
            it = self.typeof(sp, tgt.slice, types)
            if it not in _INT:
                self.fail(src, tgt, "an array index that is not an integer")
            if t not in _NUM:
                self.fail(src, tgt, "storing a non-number in an array")
        else:
            self.fail(src, tgt, f"the assignment target {ast.unparse(tgt)!r}")

    def _range_args(self, sp, st, types):
        it = st.iter
        if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range"
                and self._global(sp.src, "range", it) is builtins.range and not it.keywords and 1 <= len(it.args) <= 3):
            self.fail(sp.src, st, "a for loop over something else than range(...)")
        for a_ in it.args:
            if self.typeof(sp, a_, types) not in _INT:
                self.fail(sp.src, a_, "a range() bound that is not an integer")
        if len(it.args) == 3:
            step = _const_int(it.args[2])
            if step is None or step == 0:
                self.fail(sp.src, it.args[2], "a range() step that is not a non-zero integer constant")
        return it.args

    def typeof(self, sp, e, types, want_tuple=False, statement=False):
        src = sp.src
        if isinstance(e, ast.Constant):
            v = e.value
            if isinstance(v, bool):
                return B
            if isinstance(v, int):
                return I
            if isinstance(v, float):
                return F
            self.fail(src, e, f"the constant {v!r}")
        if isinstance(e, ast.Name):
            if e.id in types:
                return types[e.id]
            v = self._global(src, e.id, e)
            return self._const_type(src, e, v)
        if isinstance(e, ast.BinOp):
            if isinstance(e.op, ast.Mod):
                lt, rt = self.typeof(sp, e.left, types), self.typeof(sp, e.right, types)
                if lt not in _INT or rt not in _INT:
                    self.fail(src, e, "'%' of floats (only integers: fmod rounds differently from Python's %)")
                return I
            if type(e.op) not in _BINOPS:
                self.fail(src, e, _UNSUPPORTED_BINOP.get(type(e.op), f"the operator {type(e.op).__name__}"))
            lt, rt = self.typeof(sp, e.left, types), self.typeof(sp, e.right, types)
            for t in (lt, rt):
                if t not in _NUM:
                    self.fail(src, e, "arithmetic on a non-number (an array or tuple)")
            if isinstance(e.op, ast.Div):
                return F
            return _unify(_promote(lt), _promote(rt))
        if isinstance(e, ast.UnaryOp):
            t = self.typeof(sp, e.operand, types)
            if t not in _NUM:
                self.fail(src, e, "a unary operator on a non-number")
            if isinstance(e.op, ast.Not):
                return B
            if isinstance(e.op, (ast.USub, ast.UAdd)):
                return _promote(t)
            self.fail(src, e, "the operator '~'")
        if isinstance(e, ast.BoolOp):
            for v in e.values:
                if self.typeof(sp, v, types) not in _NUM:
                    self.fail(src, e, "'and'/'or' on a non-number")
            return B
        if isinstance(e, ast.Compare):
            for op in e.ops:
                if type(op) not in _CMPOPS:
                    self.fail(src, e, f"the comparison {type(op).__name__} ('is', 'in' are not numbers)")
            for v in [e.left] + e.comparators:
                if self.typeof(sp, v, types) not in _NUM:
                    self.fail(src, e, "a comparison of non-numbers")
            if len(e.ops) > 1:
                for v in e.comparators[:-1]:
                    if any(isinstance(n, ast.Call) for n in ast.walk(v)):
                        self.fail(src, e, "a chained comparison whose middle term calls a function (evaluated "
                                          "once in Python, twice in C)")
            return B
        if isinstance(e, ast.IfExp):
            self.typeof(sp, e.test, types)
            a_, b_ = self.typeof(sp, e.body, types), self.typeof(sp, e.orelse, types)
            if a_ not in _NUM or b_ not in _NUM:
                self.fail(src, e, "a conditional expression of non-numbers")
            return _unify(a_, b_)
        if isinstance(e, ast.Subscript):
            base = e.value
            if isinstance(base, ast.Attribute) and base.attr == "shape":
                arr = base.value
                if not (isinstance(arr, ast.Name) and types.get(arr.id) == A and _const_int(e.slice) == 0):
                    self.fail(src, e, "a .shape other than array.shape[0]")
                return I
            if isinstance(base, ast.Name) and isinstance(types.get(base.id), tuple):
                k = _const_int(e.slice)
                if k is None or not 0 <= k < len(types[base.id]):
                    self.fail(src, e, f"an index of the tuple {base.id!r} that is not a constant in range")
                return types[base.id][k]
            if isinstance(base, ast.Name) and base.id not in types:
                self.fail(src, e, f"the global array {base.id!r} (only int and float constants can be frozen into C; "
                                  "put the values in the packed parameters p)")
            if not (isinstance(base, ast.Name) and types.get(base.id) == A):
                self.fail(src, e, "indexing something else than an array parameter")
            if isinstance(e.slice, ast.Slice):
                sl = e.slice
                if sl.step is not None:
                    self.fail(src, e, "a slice with a step")
                for part in (sl.lower, sl.upper):
                    if part is not None and self.typeof(sp, part, types) not in _INT:
                        self.fail(src, e, "a slice bound that is not an integer")
                return A
            if isinstance(e.slice, ast.Tuple):
                self.fail(src, e, "a multi-dimensional index")
            if self.typeof(sp, e.slice, types) not in _INT:
                self.fail(src, e, "an array index that is not an integer")
            k = _const_int(e.slice)
            if k is not None and k < 0:
                self.fail(src, e, "a negative index (wraps around in Python, not in C)")
            return F
        if isinstance(e, ast.Attribute):
            obj = self._static_attr(src, e)
            return self._const_type(src, e, obj)
        if isinstance(e, ast.Call):
            return self._call_type(sp, e, types, want_tuple, statement)
        self.fail(src, e, _expr_name(e))

    def _const_type(self, src, node, v):
        if isinstance(v, (bool, np.bool_)):
            return B
        if isinstance(v, (int, np.integer)):
            return I
        if isinstance(v, (float, np.floating)):
            return F
        self.fail(src, node, f"the global {ast.unparse(node)!r} of type {type(v).__name__} (only int and float "
                             "constants can be frozen into C)")

    def _call_args(self, sp, e, callee_src):
        """the call's arguments in parameter order (keywords and defaults filled in)"""
        params = [a.arg for a in callee_src.tree.args.args]
        defaults = callee_src.tree.args.defaults
        out = list(e.args)
        if any(isinstance(a, ast.Starred) for a in out):
            self.fail(sp.src, e, "a call with *args")
        kw = {}
        for k in e.keywords:
            if k.arg is None:
                self.fail(sp.src, e, "a call with **kwargs")
            kw[k.arg] = k.value
        if len(out) > len(params):
            self.fail(sp.src, e, f"a call of {callee_src.name} with too many arguments")
        for i in range(len(out), len(params)):
            name = params[i]
            if name in kw:
                out.append(kw.pop(name))
            else:
                j = i - (len(params) - len(defaults))
                if j < 0:
                    self.fail(sp.src, e, f"a call of {callee_src.name} without its argument {name!r}")
                out.append(defaults[j])
        if kw:
            self.fail(sp.src, e, f"a call of {callee_src.name} with unknown keyword(s) {sorted(kw)}")
        return out

    def _call_type(self, sp, e, types, want_tuple, statement):
        src = sp.src
        kind, obj = self._resolve_callee(src, e.func, types)
        if kind == "intrinsic":
            cname, rt = obj
            if e.keywords:
                self.fail(src, e, f"keyword arguments to {ast.unparse(e.func)}")
            ts = [self.typeof(sp, a, types) for a in e.args]
            if cname == "len":
                if len(e.args) != 1 or not (isinstance(e.args[0], ast.Name) and ts[0] == A):
                    self.fail(src, e, "len() of something else than an array parameter")
                return I
            for t in ts:
                if t not in _NUM:
                    self.fail(src, e, f"{ast.unparse(e.func)}() of a non-number")
            nargs = {"min": None, "max": None, "atan2": 2, "hypot": 2, "copysign": 2, "fmod": 2, "pow": 2}
            want = nargs.get(cname, 1)
            if (want is None and len(ts) < 2) or (want is not None and len(ts) != want):
                self.fail(src, e, f"{ast.unparse(e.func)}() with {len(ts)} argument(s)")
            if rt is None:
                if cname == "abs":
                    return _promote(ts[0])
                t = None
                for x in ts:
                    t = _unify(t, x)
                return t
            if rt == "int-of":
                return I
            return rt
        callee_src = self._source(obj)
        args = self._call_args(sp, e, callee_src)
        argtypes = tuple(_promote_b(self.typeof(sp, a, types)) if not self._is_array(sp, a, types) else A
                         for a in args)
        for a_, t in zip(args, argtypes):
            if isinstance(t, tuple):
                self.fail(src, a_, "passing a tuple")
        if None in argtypes:
            return None
        callee = self.spec(obj, argtypes)
        if isinstance(callee.ret, tuple) and not want_tuple:
            self.fail(src, e, f"using the tuple result of {callee_src.name} other than in 'a, b = {callee_src.name}(...)'")
        if callee.ret is None and not statement:
            self.fail(src, e, f"using the result of {callee_src.name}, which returns nothing")
        return callee.ret

    def _is_array(self, sp, a, types) -> bool:
        if isinstance(a, ast.Name) and types.get(a.id) == A:
            return True
        return isinstance(a, ast.Subscript) and isinstance(a.slice, ast.Slice)

    # -- array parameters: written? length needed? ----------------------------------------------------
    def _analyse_arrays(self, sp):
        arrays = {n for n, t in zip(sp.params, sp.argtypes) if t == A}
        types = dict(zip(sp.params, sp.argtypes))
        types.update(sp.vars)
        for node in ast.walk(sp.src.tree):
            if isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
                tgts = node.targets if isinstance(node, ast.Assign) else [node.target]
                for t in tgts:
                    for sub in (t.elts if isinstance(t, ast.Tuple) else [t]):
                        if isinstance(sub, ast.Subscript) and isinstance(sub.value, ast.Name) and sub.value.id in arrays:
                            sp.writes.add(sub.value.id)
            elif isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute) \
                    and node.value.attr == "shape" and isinstance(node.value.value, ast.Name):
                sp.needs_len.add(node.value.value.id)
            elif isinstance(node, ast.Call):
                if isinstance(node.func, ast.Name) and node.func.id == "len" and node.args \
                        and isinstance(node.args[0], ast.Name) and node.args[0].id in arrays:
                    sp.needs_len.add(node.args[0].id)
                    continue
                try:
                    kind, obj = self._resolve_callee(sp.src, node.func, types)
                except KernelTranslationError:
                    continue
                if kind != "helper":
                    continue
                callee_src = self._source(obj)
                args = self._call_args(sp, node, callee_src)
                argtypes = tuple(A if self._is_array(sp, a, types) else _promote_b(self.typeof(sp, a, types))
                                 for a in args)
                callee = self.specs[(id(callee_src.py), argtypes)]
                for pname, a in zip(callee.params, args):
                    base = a.value if isinstance(a, ast.Subscript) else a
                    if isinstance(base, ast.Name) and base.id in arrays:
                        if pname in callee.writes:
                            sp.writes.add(base.id)
                        if pname in callee.needs_len and isinstance(a, ast.Name):
                            sp.needs_len.add(base.id)
                        if pname in callee.needs_len and isinstance(a, ast.Subscript) and a.slice.upper is None:
                            sp.needs_len.add(base.id)
            if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Slice) and node.slice.upper is None \
                    and isinstance(node.value, ast.Name) and node.value.id in arrays:
                sp.needs_len.add(node.value.id)

    # -- emission -------------------------------------------------------------------------------------
    def reserve_names(self, top) -> None:
        """one C base name per helper function (its Python name without leading '_'), reserved before any
        function is written, so that no local can take it"""
        self.base_names = {}
        for key in sorted({id(sp.src.py): sp.src for sp in self.specs.values() if sp is not top}.items(),
                          key=lambda kv: (kv[1].module, kv[1].name)):
            src = key[1]
            base = src.name.lstrip("_") or "helper"
            while base in _C_RESERVED or base in self.cnames:
                base += "_"
            self.base_names[id(src.py)] = base
            self.cnames.add(base)
        self.emitted_count = {}

    def emit_helper(self, sp) -> None:
        """C definition of a helper specialisation (callees first) into self.order"""
        if sp.cname:
            return
        base = self.base_names[id(sp.src.py)]
        n = self.emitted_count.get(base, 0)
        self.emitted_count[base] = n + 1
        sp.cname = base if n == 0 else f"{base}_{n + 1}"
        self.cnames.add(sp.cname)
        em = _Emitter(self, sp, top=False)
        text = em.function()
        self.order.append(text)


def _promote(t):
    return I if t == B else t


def _promote_b(t):
    return t


def _const_int(node):
    if isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        v = _const_int(node.operand)
        return None if v is None else -v
    return None


_STMT_NAMES = {"Try": "a try/except", "TryStar": "a try/except*", "With": "a with block", "Raise": "raise",
               "Assert": "assert", "Global": "global", "Nonlocal": "nonlocal", "Delete": "del",
               "Import": "import", "ImportFrom": "import", "FunctionDef": "a nested function",
               "AsyncFunctionDef": "a nested function", "ClassDef": "a class definition", "Match": "match",
               "AsyncFor": "async for", "AsyncWith": "async with"}
_EXPR_NAMES = {"Lambda": "a lambda", "ListComp": "a list comprehension", "SetComp": "a set comprehension",
               "DictComp": "a dict comprehension", "GeneratorExp": "a generator expression", "List": "a list",
               "Tuple": "a tuple", "Dict": "a dict", "Set": "a set", "JoinedStr": "an f-string",
               "NamedExpr": "':='", "Starred": "'*' unpacking", "Await": "await", "Yield": "yield",
               "YieldFrom": "yield from", "Slice": "a slice"}


def _stmt_name(st) -> str:
    return _STMT_NAMES.get(type(st).__name__, f"the statement {type(st).__name__}")


def _expr_name(e) -> str:
    return _EXPR_NAMES.get(type(e).__name__, f"the expression {type(e).__name__}")


# ------------------------------------------------------------------------------------------------
# C text of one specialisation
# ------------------------------------------------------------------------------------------------
class _Emitter:
    def __init__(self, tr: _Translator, sp: _Spec, top: bool, c_name: str = "", params_name: str = "",
                 state_param: str = "st"):
        self.tr, self.sp, self.src, self.top = tr, sp, sp.src, top
        self.types = dict(zip(sp.params, sp.argtypes))
        self.types.update(sp.vars)
        self.names = {}
        taken = set(_C_RESERVED) | tr.cnames | {lay.c_name(f) for lay in tr.layouts + tr.used_layouts for f in lay.fields}
        for n in list(sp.params) + sorted(sp.vars):
            c = n
            while c in taken or not c.isascii():
                if not c.isascii():
                    raise KernelTranslationError(f"cannot export kernel {tr.kernel.name!r} to C: the non-ASCII name "
                                                 f"{n!r} ({self.src.where(self.src.tree)})")
                c += "_"
            self.names[n] = c
            taken.add(c)
        self.taken = taken
        self.elems = {n: [self._fresh(f"{self.names[n]}_{i}") for i in range(len(t))]
                      for n, t in sorted(sp.vars.items()) if isinstance(t, tuple)}
        self.lens = {} if top else {n: self._fresh(f"{self.names[n]}_n") for n in sorted(sp.needs_len)}
        self.outs = []
        if isinstance(sp.ret, tuple):
            self.outs = [self._fresh(f"ret{i}") for i in range(len(sp.ret))]
        self.c_name, self.params_name, self.state_param = c_name, params_name, state_param
        self.read = self._reads()
        self.last_line = self.src.tree.body[0].lineno - 1 if self.src.tree.body else 0
        self.declared = set()
        self._typecache = {}

    def _fresh(self, base: str) -> str:
        c = base
        while c in self.taken:
            c += "_"
        self.taken.add(c)
        return c

    def _reads(self) -> set:
        out = set()
        for node in ast.walk(self.src.tree):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
                out.add(node.id)
            elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
                out.add(node.target.id)
        return out

    def fail(self, node, what):
        self.tr.fail(self.src, node, what)

    # -- the function ---------------------------------------------------------------------------
    def function(self) -> str:
        sp, src = self.sp, self.src
        args = []
        for n, t in zip(sp.params, sp.argtypes):
            if t == A:
                args.append(f"{'' if n in sp.writes else 'const '}double *{self.names[n]}")
                if n in sp.needs_len:
                    args.append(f"long long {self.lens[n]}")
            else:
                args.append(f"{_CTYPE[t]} {self.names[n]}")
        if isinstance(sp.ret, tuple):
            args += [f"{_CTYPE[_promote_b(t)]} *{o}" for t, o in zip(sp.ret, self.outs)]
            rtype = "void"
        else:
            rtype = "void" if sp.ret is None else _CTYPE[sp.ret]
        doc = ast.get_docstring(src.tree)
        head = f"/* {_short(src.file)}:{src.first} {src.name}" + (f": {_comment(doc.splitlines()[0])}" if doc else "") + " */"
        lines = [head, f"static inline {rtype} {sp.cname}({', '.join(args) or 'void'})", "{"]
        lines += self.prologue("    ")
        body = self.block(src.tree.body, "    ")
        if body and body[-1] == "    return;":  # the end of a void function
            body.pop()
        lines += body
        lines.append("}")
        return "\n".join(lines)

    def prologue(self, ind) -> list:
        out = []
        unused = [n for n in self.sp.params if n not in self.read]
        for n in unused:
            out.append(f"{ind}(void){self.names[n]};")
        # locals first assigned inside a nested block (or read before) are declared here, initialised
        top_first = self._top_level_first_assignments()
        groups = {}
        for n, t in sorted(self.sp.vars.items()):
            if isinstance(t, tuple):  # a tuple local: one C local per element
                for e, et in zip(self.elems[n], t):
                    et = _promote_b(et)
                    out.append(f"{ind}{_CTYPE[et]} {e} = {'0.0' if et == F else '0'};")
                self.declared.add(n)
                continue
            if n in top_first:
                continue
            if self._is_loop_only(n):
                continue
            groups.setdefault(t, []).append(n)
        for t in (F, I, B):
            if t in groups:
                zero = "0.0" if t == F else "0"
                out.append(f"{ind}{_CTYPE[t]} " + ", ".join(f"{self.names[n]} = {zero}" for n in groups[t]) + ";")
                self.declared.update(groups[t])
        for n in self.sp.vars:
            if n not in self.read and n in self.declared:
                out.append(f"{ind}(void){self.names[n]};")
        self.top_first = top_first
        return out

    def _is_loop_only(self, n) -> bool:
        return n in self._loop_vars()

    def _loop_vars(self) -> set:
        if not hasattr(self, "_lv"):
            self._lv = set()
            for node in ast.walk(self.src.tree):
                if isinstance(node, ast.For) and isinstance(node.target, ast.Name):
                    self._lv.add(node.target.id)
            for v in self._lv:
                uses = [n for n in ast.walk(self.src.tree) if isinstance(n, ast.Name) and n.id == v]
                inside = set()
                for node in ast.walk(self.src.tree):
                    if isinstance(node, ast.For) and isinstance(node.target, ast.Name) and node.target.id == v:
                        inside.update(id(x) for x in ast.walk(node))
                outside = [u for u in uses if id(u) not in inside]
                loops = [node for node in ast.walk(self.src.tree) if isinstance(node, ast.For)
                         and isinstance(node.target, ast.Name) and node.target.id == v]
                if outside or len(loops) > 1 and self._nested_same(loops):
                    self.fail(outside[0] if outside else loops[0],
                              f"the loop variable {v!r} used outside its loop (Python keeps its last value, C does not)")
        return self._lv

    def _nested_same(self, loops) -> bool:
        for a in loops:
            for b in loops:
                if a is not b and any(x is b for x in ast.walk(a)):
                    return True
        return False

    def _top_level_first_assignments(self) -> set:
        """locals whose first appearance is a plain assignment directly in the function body"""
        seen, out = set(), set()
        for st in self.src.tree.body:
            names_here = {n.id for n in ast.walk(st) if isinstance(n, ast.Name)}
            if isinstance(st, ast.Assign) and len(st.targets) == 1:
                tgt = st.targets[0]
                tg = [tgt] if isinstance(tgt, ast.Name) else (tgt.elts if isinstance(tgt, ast.Tuple) else [])
                value_names = {n.id for n in ast.walk(st.value) if isinstance(n, ast.Name)}
                for t in tg:
                    if isinstance(t, ast.Name) and t.id in self.sp.vars and t.id not in seen \
                            and t.id not in value_names:
                        out.add(t.id)
            seen |= names_here
        return out

    # -- statements -------------------------------------------------------------------------------
    def comments_before(self, line, ind) -> list:
        out = []
        for ln in sorted(k for k in self.src.comments if self.last_line < k < line):
            out.append(f"{ind}/* {_comment(self.src.comments[ln])} */")
        return out

    def trailing(self, first, last) -> str:
        cs = [self.src.comments[k] for k in sorted(self.src.comments) if first <= k <= last]
        return ("  /* " + _comment(" ".join(cs)) + " */") if cs else ""

    def block(self, body, ind) -> list:
        out = []
        for st in body:
            out += self.stmt(st, ind)
        return out

    def stmt(self, st, ind) -> list:
        out = self.comments_before(st.lineno, ind)
        if isinstance(st, (ast.If, ast.While, ast.For)):
            head_end = (st.test if isinstance(st, (ast.If, ast.While)) else st.iter).end_lineno
            tail = self.trailing(st.lineno, head_end)
            self.last_line = head_end
        else:
            tail = self.trailing(st.lineno, st.end_lineno)
            self.last_line = st.end_lineno
        if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
            return out  # docstring
        if isinstance(st, ast.Assign):
            out += [ind + line for line in self.assign(st)]
        elif isinstance(st, ast.AnnAssign):
            if st.value is not None:
                out += [ind + line for line in self.assign(ast.Assign(targets=[st.target], value=st.value,
                                                                      lineno=st.lineno))]
        elif isinstance(st, ast.AugAssign):
            op, _ = _BINOPS[type(st.op)]
            if isinstance(st.target, ast.Name):
                tt = self.types[st.target.id]
                val = self.coerce(st.value, tt)
                out.append(f"{ind}{self.names[st.target.id]} {op}= {val};")
            else:
                out.append(f"{ind}{self.lvalue(st.target)} {op}= {self.coerce(st.value, F)};")
        elif isinstance(st, ast.Expr):
            out.append(f"{ind}{self.expr(st.value, statement=True)[0]};")
        elif isinstance(st, ast.Return):
            out += [ind + line for line in self.ret(st)]
        elif isinstance(st, ast.Pass):
            if not tail:
                return out
            out.append(f"{ind};")
        elif isinstance(st, ast.Break):
            out.append(f"{ind}break;")
        elif isinstance(st, ast.Continue):
            out.append(f"{ind}continue;")
        elif isinstance(st, ast.If):
            out += self.if_(st, ind, tail)
            return out
        elif isinstance(st, ast.While):
            out.append(f"{ind}while ({self.cond(st.test)}) {{{tail}")
            out += self.block(st.body, ind + "    ")
            out.append(f"{ind}}}")
            return out
        elif isinstance(st, ast.For):
            out += self.for_(st, ind, tail)
            return out
        else:  # pragma: no cover - refused during inference
            self.fail(st, _stmt_name(st))
        if tail and out:
            out[-1] += tail
        return out

    def if_(self, st, ind, tail, prefix="if") -> list:
        out = [f"{ind}{prefix} ({self.cond(st.test)}) {{{tail}"]
        out += self.block(st.body, ind + "    ")
        if st.orelse:
            if len(st.orelse) == 1 and isinstance(st.orelse[0], ast.If):
                nxt = st.orelse[0]
                pre = self.comments_before(nxt.lineno, ind + "    ")
                self.last_line = nxt.test.end_lineno
                t2 = self.trailing(nxt.lineno, nxt.test.end_lineno)
                if pre:
                    out.append(f"{ind}}} else {{")
                    out += pre
                    out += self.if_(nxt, ind + "    ", t2)
                    out.append(f"{ind}}}")
                    return out
                sub = self.if_(nxt, ind, t2, prefix="} else if")
                return out + sub
            out.append(f"{ind}}} else {{")
            out += self.block(st.orelse, ind + "    ")
        out.append(f"{ind}}}")
        return out

    def for_(self, st, ind, tail) -> list:
        args = st.iter.args
        start, stop, step = (ast.Constant(0), args[0], None) if len(args) == 1 else (args[0], args[1],
                                                                                    args[2] if len(args) == 3 else None)
        stepv = 1 if step is None else _const_int(step)
        v = self.names[st.target.id]
        out = []
        stop_c = self.coerce(stop, I)
        assigned_in_body = {n.id for n in ast.walk(ast.Module(body=st.body, type_ignores=[]))
                            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
        simple = isinstance(stop, ast.Constant) or (isinstance(stop, ast.Name) and stop.id not in assigned_in_body) \
            or (isinstance(stop, ast.Subscript) and isinstance(stop.value, ast.Attribute))
        if not simple:
            lim = self._fresh(f"{v}_stop")
            out.append(f"{ind}const long long {lim} = {stop_c};")
            stop_c = lim
        cmp = "<" if stepv > 0 else ">"
        inc = "++" + v if stepv == 1 else (f"--{v}" if stepv == -1 else f"{v} += {stepv}")
        out.append(f"{ind}for (long long {v} = {self.coerce(start, I)}; {v} {cmp} {stop_c}; {inc}) {{{tail}")
        out += self.block(st.body, ind + "    ")
        out.append(f"{ind}}}")
        return out

    def assign(self, st) -> list:
        tgt = st.targets[0]
        if isinstance(tgt, ast.Tuple):
            if isinstance(st.value, ast.Tuple):
                pairs = list(zip(tgt.elts, st.value.elts))
                tnames = {n.id for t in tgt.elts for n in ast.walk(t) if isinstance(n, ast.Name)}
                vnames = {n.id for v in st.value.elts for n in ast.walk(v) if isinstance(n, ast.Name)}
                if not tnames & vnames:
                    out = []
                    for t, v in pairs:
                        out += self.assign(ast.Assign(targets=[t], value=v, lineno=st.lineno))
                    return out
                tmps, out = [], []
                for t, v in pairs:
                    tt = self._target_type(t)
                    tmp = self._fresh("tmp")
                    tmps.append(tmp)
                    out.append(f"const {_CTYPE[tt]} {tmp} = {self.coerce(v, tt)};")
                for t, tmp in zip(tgt.elts, tmps):
                    out.append(f"{self.lvalue(t)} = {tmp};")
                return out
            # a, b = helper(...): out-pointers
            outs, pre = [], []
            for t in tgt.elts:
                if not isinstance(t, ast.Name):
                    self.fail(t, "unpacking a helper's result into something else than plain names")
                name = t.id
                if name in self.top_first and name not in self.declared:
                    pre.append(name)
                outs.append(f"&{self.names[name]}")
            decl = []
            for t in (F, I, B):
                ns = [n for n in pre if self.types[n] == t]
                if ns:
                    decl.append(f"{_CTYPE[t]} " + ", ".join(self.names[n] for n in ns) + ";")
                    decl += [f"(void){self.names[n]};" for n in ns if n not in self.read]
                    self.declared.update(ns)
            call, _ = self.call(st.value, extra=outs, statement=True)
            return decl + [f"{call};"]
        if isinstance(tgt, ast.Name) and tgt.id in self.elems:
            call, _ = self.call(st.value, extra=[f"&{e}" for e in self.elems[tgt.id]], statement=True)
            return [f"{call};"]
        if isinstance(tgt, ast.Name):
            name = tgt.id
            t = self.types[name]
            val = self.coerce(st.value, t)
            if name in self.top_first and name not in self.declared and name not in self.sp.params:
                self.declared.add(name)
                unused = [] if name in self.read else [f"(void){self.names[name]};"]
                return [f"{_CTYPE[t]} {self.names[name]} = {val};"] + unused
            return [f"{self.names[name]} = {val};"]
        return [f"{self.lvalue(tgt)} = {self.coerce(st.value, F)};"]

    def _target_type(self, t):
        if isinstance(t, ast.Name):
            return self.types[t.id]
        return F

    def lvalue(self, tgt) -> str:
        if isinstance(tgt, ast.Name):
            return self.names[tgt.id]
        base = self.names[tgt.value.id]
        return f"{base}[{self.expr(tgt.slice)[0]}]"

    def ret(self, st) -> list:
        sp = self.sp
        if st.value is None:
            if self.top:
                self.fail(st, "a kernel 'return' without a voltage")
            return ["return;"]
        if isinstance(sp.ret, tuple):
            if not isinstance(st.value, ast.Tuple):  # pragma: no cover - refused in inference
                self.fail(st, "returns of different shapes")
            out = [f"*{o} = {self.coerce(v, _promote_b(t))};" for o, v, t in zip(self.outs, st.value.elts, sp.ret)]
            return out + ["return;"]
        if self.top:
            return [f"return {self.coerce(st.value, F)};"]
        return [f"return {self.coerce(st.value, sp.ret)};"]

    # -- expressions: (text, precedence) ------------------------------------------------------------
    def typeof(self, e):
        key = id(e)
        if key not in self._typecache:  # the types are final here: each node is typed once
            self._typecache[key] = (e, self.tr.typeof(self.sp, e, self.types, want_tuple=False, statement=True))
        return self._typecache[key][1]

    def coerce_prec(self, e, to):
        """(C text, precedence) of expression ``e`` converted to type ``to`` (explicit casts, as numba converts)"""
        t = self.typeof(e)
        k = _const_int(e)
        if to == F and t in (B, I) and (k is not None or isinstance(e, ast.Constant)):
            v = float(k if k is not None else e.value)
            return c_literal(v), (_P_UNARY if v < 0 or math.copysign(1.0, v) < 0 else _P_ATOM)
        text, prec = self.expr(e)
        if to == F and t in (B, I):
            return f"(double){_paren(text, prec, _P_UNARY)}", _P_UNARY
        return text, prec

    def coerce(self, e, to) -> str:
        return self.coerce_prec(e, to)[0]

    def cond(self, e) -> str:
        """C text of ``e`` as a condition (Python truthiness: non-zero, NaN is true)"""
        if isinstance(e, ast.BoolOp):
            op, prec = ("&&", _P_AND) if isinstance(e.op, ast.And) else ("||", _P_OR)
            parts = []
            for v in e.values:
                text, p = self._cond_p(v)
                parts.append(f"({text})" if isinstance(v, ast.BoolOp) else _paren(text, p, prec))
            return f" {op} ".join(parts)
        return self._cond_p(e)[0]

    def _cond_p(self, e):
        if isinstance(e, ast.BoolOp):
            prec = _P_AND if isinstance(e.op, ast.And) else _P_OR
            return self.cond(e), prec
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.Not):
            inner, p = self._cond_p(e.operand)
            return f"!{_paren(inner, p, _P_UNARY)}", _P_UNARY
        return self.expr(e)

    def expr(self, e, statement=False):
        src = self.src
        if isinstance(e, ast.Constant):
            v = e.value
            if isinstance(v, bool):
                return ("1" if v else "0"), _P_ATOM
            if isinstance(v, int):
                return str(v), _P_ATOM
            return c_literal(v), _P_ATOM
        if isinstance(e, ast.Name):
            if e.id in self.names:
                return self.names[e.id], _P_ATOM
            v = self.tr._global(src, e.id, e)
            return self._const(e, e.id, v)
        if isinstance(e, ast.Attribute):
            obj = self.tr._static_attr(src, e)
            if isinstance(e.value, ast.Name) and self.tr._global(src, e.value.id, e) is math and e.attr in _CONSTANTS:
                return c_literal(_CONSTANTS[e.attr]), _P_ATOM
            return self._const(e, None, obj)
        if isinstance(e, ast.BinOp) and isinstance(e.op, ast.Mod):
            self.tr.intrinsics.add("ps_lmod")
            return f"ps_lmod({self.coerce(e.left, I)}, {self.coerce(e.right, I)})", _P_ATOM
        if isinstance(e, ast.BinOp):
            op, prec = _BINOPS[type(e.op)]
            t = self.typeof(e)
            want = F if isinstance(e.op, ast.Div) else t
            lt, lp = self.coerce_prec(e.left, want)
            rt, rp = self.coerce_prec(e.right, want)
            return f"{_paren(lt, lp, prec)} {op} {_paren(rt, rp, prec, strict=True)}", prec
        if isinstance(e, ast.UnaryOp):
            if isinstance(e.op, ast.Not):
                return self._cond_p(e)
            text, p = self.expr(e.operand)
            if isinstance(e.op, ast.USub):
                inner = _paren(text, p, _P_UNARY, strict=True)
                if inner.startswith("-"):
                    inner = f"({inner})"
                return f"-{inner}", _P_UNARY
            return f"+{_paren(text, p, _P_UNARY, strict=True)}", _P_UNARY
        if isinstance(e, ast.BoolOp):
            for v in e.values:
                if self.typeof(v) != B:
                    self.fail(e, "'and'/'or' of numbers used as a value (Python returns one of the operands, C 0 or 1; "
                                 "compare explicitly)")
            prec = _P_AND if isinstance(e.op, ast.And) else _P_OR
            return self.cond(e), prec
        if isinstance(e, ast.Compare):
            parts = []
            left = e.left
            for op, right in zip(e.ops, e.comparators):
                sym, prec = _CMPOPS[type(op)]
                lt_, rt_ = self.typeof(left), self.typeof(right)
                t = _unify(_promote(lt_), _promote(rt_))
                a_, ap = self.coerce_prec(left, t)
                b_, bp = self.coerce_prec(right, t)
                parts.append((f"{_paren(a_, ap, _P_REL + 1)} {sym} {_paren(b_, bp, _P_REL + 1)}", prec))
                left = right
            if len(parts) == 1:
                return parts[0]
            return " && ".join(_paren(t, p, _P_AND) for t, p in parts), _P_AND
        if isinstance(e, ast.IfExp):
            t = self.typeof(e)
            c = self.cond(e.test)
            cp = self._cond_p(e.test)[1]
            a_, ap = self.coerce_prec(e.body, t)
            b_, bp = self.coerce_prec(e.orelse, t)
            return (f"{_paren(c, cp, _P_ATOM)} ? {_paren(a_, ap, _P_COND, strict=True)} : "
                    f"{_paren(b_, bp, _P_COND, strict=True)}"), _P_COND
        if isinstance(e, ast.Subscript):
            base = e.value
            if isinstance(base, ast.Attribute) and base.attr == "shape":
                return self.length_of(base.value.id), _P_ATOM
            if base.id in self.elems:
                return self.elems[base.id][_const_int(e.slice)], _P_ATOM
            return f"{self.names[base.id]}[{self.expr(e.slice)[0]}]", _P_ATOM
        if isinstance(e, ast.Call):
            return self.call(e, statement=statement)
        self.fail(e, _expr_name(e))  # pragma: no cover - refused in inference

    def length_of(self, name) -> str:
        if self.top:
            return self.params_name if name == self.sp.params[0] else f"{self.c_name.upper()}_N_STATE"
        return self.lens[name]

    def _const(self, node, name, v):
        if name is not None:
            c = self.tr._layout_name(self.src, name, v)
            if c is not None:
                return c, _P_ATOM
        if isinstance(v, (bool, np.bool_)):
            return ("1" if v else "0"), _P_ATOM
        if isinstance(v, (int, np.integer)):
            return str(int(v)), _P_ATOM
        if isinstance(v, (float, np.floating)):
            return c_literal(float(v)), _P_ATOM
        self.fail(node, f"the global {ast.unparse(node)!r} of type {type(v).__name__}")  # pragma: no cover

    def call(self, e, extra=(), statement=False):
        kind, obj = self.tr._resolve_callee(self.src, e.func, self.types)
        if kind == "intrinsic":
            return self.intrinsic(e, *obj)
        callee_src = self.tr._source(obj)
        args = self.tr._call_args(self.sp, e, callee_src)
        argtypes = tuple(A if self.tr._is_array(self.sp, a, self.types) else _promote_b(self.typeof(a)) for a in args)
        callee = self.tr.specs[(id(callee_src.py), argtypes)]
        self.tr.emit_helper(callee)
        cargs = []
        for pname, a, t in zip(callee.params, args, argtypes):
            if t == A:
                if isinstance(a, ast.Subscript):
                    base = self.names[a.value.id]
                    lo = a.slice.lower
                    lo_c = "0" if lo is None else self.coerce(lo, I)
                    cargs.append(base if lo_c == "0" else f"&{base}[{lo_c}]")
                    if pname in callee.needs_len:
                        cargs.append(self._slice_len(a))
                else:
                    cargs.append(self.names[a.id])
                    if pname in callee.needs_len:
                        cargs.append(self.length_of(a.id))
            else:
                cargs.append(self.coerce(a, t))
        cargs += list(extra)
        return f"{callee.cname}({', '.join(cargs)})", _P_ATOM

    def _slice_len(self, a) -> str:
        sl = a.slice
        if sl.upper is None:
            full = self.length_of(a.value.id)
            return full if sl.lower is None else f"{full} - {_paren(*self.expr(sl.lower), _P_ADD, strict=True)}"
        if sl.lower is None or _const_int(sl.lower) == 0:
            return self.coerce(sl.upper, I)
        up, lo = sl.upper, sl.lower
        if isinstance(up, ast.BinOp) and isinstance(up.op, ast.Add) and ast.dump(up.left) == ast.dump(lo):
            return self.coerce(up.right, I)
        ut, up_p = self.expr(up)
        lt, lp = self.expr(lo)
        return f"{_paren(ut, up_p, _P_ADD)} - {_paren(lt, lp, _P_ADD, strict=True)}"

    def intrinsic(self, e, cname, rt):
        ts = [self.typeof(a) for a in e.args]
        if cname == "len":
            return self.length_of(e.args[0].id), _P_ATOM
        if cname == "int":
            t, p = self.expr(e.args[0])
            return (f"(long long){_paren(t, p, _P_UNARY)}" if ts[0] == F else t), (_P_UNARY if ts[0] == F else p)
        if cname == "float":
            return self.coerce_prec(e.args[0], F)
        if cname == "bool":
            t, p = self.expr(e.args[0])
            return f"{_paren(t, p, _P_EQ)} != 0", _P_EQ
        if cname == "abs":
            t = _promote(ts[0])
            if t == F:
                return f"fabs({self.coerce(e.args[0], F)})", _P_ATOM
            self.tr.intrinsics.add("labs")
            return f"ps_labs({self.coerce(e.args[0], I)})", _P_ATOM
        if cname in ("min", "max"):
            t = None
            for x in ts:
                t = _unify(t, x)
            t = _promote(t)
            fn = f"ps_{'f' if t == F else 'l'}{cname}"
            self.tr.intrinsics.add(fn)
            text = self.coerce(e.args[0], t)
            for a in e.args[1:]:
                text = f"{fn}({text}, {self.coerce(a, t)})"
            return text, _P_ATOM
        if rt == "int-of":
            return f"(long long){cname}({self.coerce(e.args[0], F)})", _P_UNARY
        args = ", ".join(self.coerce(a, F) for a in e.args)
        return f"{cname}({args})", _P_ATOM


def _paren(text: str, prec: int, parent: int, strict: bool = False) -> str:
    """parenthesise ``text`` (of precedence ``prec``) as an operand of an operator of precedence ``parent``;
    ``strict``: also at equal precedence (right operands: keeps Python's association)"""
    if prec < parent or (strict and prec == parent):
        return f"({text})"
    return text


def _comment(text: str) -> str:
    return " ".join(str(text).replace("*/", "* /").replace("/*", "/ *").split())


_INTRINSIC_C = {
    "labs": "static inline long long ps_labs(long long a) { return a < 0 ? -a : a; }",
    "ps_fmin": "static inline double ps_fmin(double a, double b) { return b < a ? b : a; }  /* Python's min(a, b) */",
    "ps_fmax": "static inline double ps_fmax(double a, double b) { return b > a ? b : a; }  /* Python's max(a, b) */",
    "ps_lmin": "static inline long long ps_lmin(long long a, long long b) { return b < a ? b : a; }",
    "ps_lmax": "static inline long long ps_lmax(long long a, long long b) { return b > a ? b : a; }",
    "ps_lmod": ("static inline long long ps_lmod(long long a, long long b)  /* Python's a % b (0 for b = 0, where "
                "numba raises) */\n{\n    long long r = b == 0 ? 0 : a % b;\n    return (r != 0 && ((r < 0) != (b < 0))) ? "
                "r + b : r;\n}"),
}


@dataclass(frozen=True)
class CKernel:
    """The C translation of a kernel."""

    helpers: str
    """static inline C functions of every helper the kernel calls (callees first)"""
    step: str
    """the definition of ``double NAME_step(NAME_state *st, double y, double r, double r_dot, double r_ddot)``"""
    layouts: tuple
    """the layouts whose C enum names the code uses (the family's first)"""


def translate_kernel(kernel, *, layouts, name: str, function: str | None = None, static: bool = False,
                     params_array: str | None = None, state: str = "s") -> CKernel:
    """Translate ``kernel`` (a numba ``step(p, s, y, r, r_dot, r_ddot) -> u``) to C for the export ``name``.

    ``layouts``: the family's parameter and state :class:`Layout` (their constants become C enum names).
    The C function is ``double FUNCTION(NAME_state *st, ...)`` (default ``name_step``; ``static``: a
    file-local one) over the parameter array ``params_array`` (default ``NAME_PARAMS``; its length is the
    same name with ``_PARAMS`` replaced by ``_N_PARAMS``) and the state array ``st->STATE``.
    Raises :class:`KernelTranslationError` for a construct the translation does not support.
    """
    tr = _Translator(kernel, layouts)
    src = tr.kernel
    params = [a.arg for a in src.tree.args.args]
    if len(params) != 6:
        raise KernelTranslationError(f"cannot export kernel {src.name!r} to C: a controller kernel takes (p, s, y, r, "
                                     f"r_dot, r_ddot), it takes {params} ({src.where(src.tree)})")
    sp = tr.spec(kernel, (A, A, F, F, F, F))
    if sp.ret not in _NUM:
        raise KernelTranslationError(f"cannot export kernel {src.name!r} to C: it must return the voltage, a number "
                                     f"({src.where(src.tree)})")
    p_name, s_name = params[0], params[1]
    if p_name in sp.writes:
        node = next((n for n in ast.walk(src.tree) if isinstance(n, ast.Subscript) and isinstance(n.ctx, ast.Store)
                     and isinstance(n.value, ast.Name) and n.value.id == p_name), src.tree)
        raise KernelTranslationError(f"cannot export kernel {src.name!r} to C: it writes its parameter vector "
                                     f"{p_name!r}, which is read-only ({src.where(node)})")
    NAME = name.upper()
    parr = f"{NAME}_PARAMS" if params_array is None else params_array
    sp.cname = f"{name}_step" if function is None else function
    tr.cnames.add(sp.cname)
    tr.reserve_names(sp)
    em = _Emitter(tr, sp, top=True, c_name=name, params_name=parr[:-len("_PARAMS")] + "_N_PARAMS"
                  if parr.endswith("_PARAMS") else f"{NAME}_N_PARAMS")
    st = "st"  # reserved: no local takes it
    body = ["{", f"    const double *{em.names[p_name]} = {parr};", f"    double *{em.names[s_name]} = {st}->{state};"]
    body += em.prologue("    ")
    body += em.block(src.tree.body, "    ")
    body.append("}")
    y, r, rd, rdd = (em.names[n] for n in params[2:])
    doc = ast.get_docstring(src.tree)
    head = f"/* {_short(src.file)}:{src.first} {src.name}" + (f": {_comment(doc.splitlines()[0])}" if doc else "") + " */"
    step = "\n".join([head, f"{'static inline ' if static else ''}double {sp.cname}({name}_state *{st}, double {y}, double {r}, "
                             f"double {rd}, double {rdd})"] + body)
    helpers = [_INTRINSIC_C[k] for k in sorted(tr.intrinsics)] + tr.order
    used = list(layouts) + [lay for lay in tr.used_layouts if lay not in layouts]
    return CKernel(helpers="\n\n".join(helpers), step=step, layouts=tuple(used))


_ARGTYPES = {"array": A, "int": I, "float": F, "bool": B}


def translate_functions(functions, *, layouts=()) -> tuple[str, dict]:
    """Translate compiled functions (and every helper they call) to ``static inline`` C functions.

    ``functions``: ``[(numba dispatcher, argument types), ...]`` with the types as "array", "int",
    "float" or "bool" (one specialisation each). ``layouts``: :class:`Layout` objects whose constants
    become C enum names (their enums are the caller's to emit). Returns (C text, callees first;
    {Python name: C function name}). A tuple result becomes out-pointers after the arguments, as for
    the helpers of a kernel. Raises :class:`KernelTranslationError` for an unsupported construct.
    """
    functions = list(functions)
    if not functions:
        raise KernelTranslationError("translate_functions needs at least one function")
    tr = _Translator(functions[0][0], layouts)
    sps = []
    for fn, types in functions:
        try:
            argtypes = tuple(_ARGTYPES[t] for t in types)
        except KeyError as exc:
            raise KernelTranslationError(f"argument type {exc.args[0]!r} of {fn!r}: use 'array', 'int', 'float' or "
                                         "'bool'") from None
        sps.append(tr.spec(fn, argtypes))
    tr.reserve_names(None)
    for sp in sps:
        tr.emit_helper(sp)
    helpers = [_INTRINSIC_C[k] for k in sorted(tr.intrinsics)] + tr.order
    return "\n\n".join(helpers), {sp.src.name: sp.cname for sp in sps}
