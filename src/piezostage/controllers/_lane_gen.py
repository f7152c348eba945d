"""The lane form of a compiled kernel: the same operations for LANES draws at once, branch-free per lane.

The batched loop (``simulation._kernels``) keeps the draws of a vector block in a structure of arrays
``F[row * LANES + lane]``. :func:`lane_form` rewrites the Python source of a scalar kernel (a
controller's ``step(p, s, y, r, r_dot, r_ddot)``, the supervisor) into a function ``f(F, n)`` that
runs it for the first n lanes of the block (n <= LANES), reading its arrays and scalar arguments from rows of F:

* the kernel's array parameters live at fixed rows (``arrays``: name -> first row), its scalar
  parameters, locals, the branch masks, the "still running" flags and the result each get a row of
  the kernel's home region (ints and bools as float64, exact);
* straight-line code runs in a ``for b in range(n)`` loop (vectorised by LLVM), a store that a
  branch or a return guards a select ``new if mask else old``; an ``if`` with only assignments
  inside is if-converted in place; any other computes the masks of its two branches in one lane
  loop and runs a branch only when some lane takes it (a branch on a parameter, e.g. tanh or sat,
  costs nothing on the lanes that do not take it); ``return`` clears the lane's running flag;
* ``for j in range(count)`` with a count that may differ per lane (the AISMC's and the PID's loops
  over their input plays) runs to the block's largest count, j one value for all lanes, each
  iteration's stores masked by ``j < count`` of the lane (a mask row, as a branch's): the values the
  loop hands on keep, on a lane past its count, what its own last iteration left;
* the kernel's compiled helpers (``numba.njit`` functions it calls) are inlined in the source.

Every lane computes exactly the scalar kernel's operations, in the same order, on the same values:
the results are bitwise those of the scalar kernel (the lanes that do not take a branch compute it
on other values and discard it). The source is read and typed by the C export's machinery
(``controllers._translate``: the same subset of Python). A construct outside it (slices, ``while``,
``break``, a return inside a loop, ...) raises :class:`LaneFormError`: the kernel then has no lane form and the batched loop calls it lane
by lane.

``python -m piezostage.controllers._dispatch_gen`` writes the lane forms of the built-in families
and of the supervisor into ``controllers/_lanes.py``.
"""

from __future__ import annotations

import ast
import builtins
import copy
import math

import numpy as np

__all__ = ["LANES", "LaneFormError", "lane_form"]

#: lanes of one vector block of the batched loop (a compile-time constant: with it the block's rows
#: sit at constant offsets of one array, so that LLVM vectorises the lane loops without runtime alias
#: checks). 16 (four AVX2 vectors): the lane forms are chains of dependent operations, and 16 lanes
#: keep twice as many of them in flight as 8; the batch ran 22 % faster than with 8
#: (benchmarks/bench_batch.py). A block runs only its first n lanes (n given at run time, a
#: multiple of 8: ``simulation._kernels.used_lanes``)
LANES = 16


class LaneFormError(Exception):
    """the kernel uses a construct the lane form does not rewrite (it runs lane by lane instead)"""


_SAFE_BUILTINS = {"abs", "min", "max", "int", "float", "bool"}


class _Frame:
    """one function being inlined: its renaming and where its result goes"""

    def __init__(self, src, ren, local_types, ret_rows, live_row, ret_types):
        self.src = src
        self.ren = ren              # name -> ast node (renamed local, kernel array, constant)
        self.local_types = local_types
        self.ret_rows = ret_rows    # rows of the result (tuple: several), or None (a final return: direct)
        self.live_row = live_row
        self.ret_types = ret_types


class _LaneGen:
    def __init__(self, kernel, arrays: dict, home: int):
        from ._translate import A, F, KernelTranslationError, _Translator

        self.A, self.F = A, F
        self.arrays = dict(arrays)
        self.home = home
        try:
            tr = _Translator(kernel, [])
            src = tr.kernel
            argtypes = tuple(A if a.arg in arrays else F for a in src.tree.args.args)
            sp = tr.spec(kernel, argtypes)
        except KernelTranslationError as exc:
            raise LaneFormError(str(exc)) from None
        self.tr = tr
        self.types = {}             # generated local name -> B / I / F
        self.rows = {}              # generated local name -> row (absolute)
        self.next_row = home
        self.n_inline = 0
        self.live = self._row("__live")
        self.ret = self._row("__ret")
        self.inputs = {}
        params = [a.arg for a in src.tree.args.args]
        ren = {}
        for name in params:
            if name in arrays:
                ren[name] = ast.Name(id=name, ctx=ast.Load())
            else:
                ren[name] = ast.Name(id="v_" + name, ctx=ast.Load())
                self.types["v_" + name] = F
                self.inputs[name] = self._row("v_" + name)
        for name, t in sp.vars.items():
            ren[name] = ast.Name(id="v_" + name, ctx=ast.Load())
            self.types["v_" + name] = t
        frame = _Frame(src, ren, sp.vars, [self.ret], self.live, [sp.ret])
        self.body = self._flatten(frame, src.tree.body)
        self.segment_locals = self._segment_locals()
        self.prelude = None         # a line the next lane loop starts with (a loop's iteration mask)

    # -- rows -------------------------------------------------------------------------------------
    def _row(self, name):
        if name not in self.rows:
            self.rows[name] = self.next_row
            self.next_row += 1
        return self.rows[name]

    def fail(self, src, node, what):
        raise LaneFormError(f"{what} ({src.where(node)})")

    # -- inlining and renaming --------------------------------------------------------------------
    def _callee(self, frame, call):
        """the njit helper a call targets, or None for an intrinsic (math.*, abs, min, ...)"""
        kind, obj = self.tr._resolve_callee(frame.src, call.func, set(frame.local_types))
        return obj if kind == "helper" else None

    def _rename(self, frame, node):
        """a copy of expression/statement ``node`` in the generated names (globals resolved to values)"""
        gen = self

        class R(ast.NodeTransformer):
            def visit_Name(self, n):
                if n.id in frame.ren:
                    new = copy.deepcopy(frame.ren[n.id])
                    if isinstance(new, ast.Name):
                        new.ctx = n.ctx
                    elif isinstance(n.ctx, ast.Store):
                        gen.fail(frame.src, n, f"assigning to the parameter {n.id!r} bound to a constant")
                    return new
                g = frame.src.globals.get(n.id, getattr(builtins, n.id, None))
                if isinstance(g, (bool, int, float, np.integer, np.floating)) and not isinstance(g, type):
                    return ast.copy_location(ast.Constant(value=g.item() if hasattr(g, "item") else g), n)
                if g is math:
                    return ast.Name(id="math", ctx=ast.Load())
                if n.id in _SAFE_BUILTINS and g is getattr(builtins, n.id):
                    return n
                gen.fail(frame.src, n, f"the name {n.id!r}")

            def visit_Attribute(self, n):
                if isinstance(n.value, ast.Name) and frame.src.globals.get(n.value.id) is math:
                    return ast.Attribute(value=ast.Name(id="math", ctx=ast.Load()), attr=n.attr, ctx=n.ctx)
                gen.fail(frame.src, n, f"the attribute {ast.unparse(n)!r}")

            def visit_Call(self, n):
                self.generic_visit(n)
                if n.keywords:
                    gen.fail(frame.src, n, "keyword arguments")
                return n

        return R().visit(copy.deepcopy(node))

    def _no_helper_calls(self, frame, node):
        for n in ast.walk(node):
            if isinstance(n, ast.Call) and self._callee(frame, n) is not None:
                self.fail(frame.src, n, "a helper call inside an expression")
            if isinstance(n, (ast.Lambda, ast.ListComp, ast.GeneratorExp, ast.Starred, ast.Slice)):
                self.fail(frame.src, n, type(n).__name__)

    def _flatten(self, frame, body):
        out = []
        for st in body:
            if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant):
                continue  # docstring
            if isinstance(st, ast.Pass):
                continue
            if isinstance(st, ast.If):
                self._no_helper_calls(frame, st.test)
                new = ast.If(test=self._rename(frame, st.test), body=self._flatten(frame, st.body),
                             orelse=self._flatten(frame, st.orelse))
                out.append(new)
                continue
            if isinstance(st, ast.For):
                out.append(self._loop_node(frame, st))
                continue
            call = None
            if isinstance(st, ast.Expr) and isinstance(st.value, ast.Call):
                call, targets = st.value, None
            elif isinstance(st, ast.Assign) and isinstance(st.value, ast.Call) and len(st.targets) == 1:
                call, targets = st.value, st.targets[0]
            if call is not None and self._callee(frame, call) is not None:
                out += self._inline(frame, call, targets)
                continue
            if isinstance(st, ast.Expr):
                self.fail(frame.src, st, "an expression statement")
            if isinstance(st, ast.Assign):
                if len(st.targets) != 1 or not isinstance(st.targets[0], (ast.Name, ast.Subscript)):
                    self.fail(frame.src, st, "a multiple or tuple assignment")
                self._no_helper_calls(frame, st.value)
                out.append(self._rename(frame, st))
            elif isinstance(st, ast.AugAssign):
                if not isinstance(st.target, (ast.Name, ast.Subscript)):
                    self.fail(frame.src, st, "an augmented assignment target")
                self._no_helper_calls(frame, st.value)
                load = copy.deepcopy(st.target)
                load.ctx = ast.Load()
                new = ast.Assign(targets=[st.target], value=ast.BinOp(left=load, op=st.op, right=st.value))
                out.append(self._rename(frame, ast.copy_location(new, st)))
            elif isinstance(st, ast.Return):
                if st.value is None:
                    self.fail(frame.src, st, "a return without a value")
                if isinstance(st.value, ast.Call) and self._callee(frame, st.value) is not None:
                    # return helper(...): the helper's result through a local of this frame
                    self.n_inline += 1
                    tmp = f"t{self.n_inline}__"
                    frame.ren[tmp] = ast.Name(id=tmp, ctx=ast.Load())
                    frame.local_types = dict(frame.local_types, **{tmp: None})
                    self.types[tmp] = "float"
                    out += self._inline(frame, st.value, ast.Name(id=tmp, ctx=ast.Store()))
                    out.append(ast.Return(value=ast.Name(id=tmp, ctx=ast.Load())))
                    continue
                self._no_helper_calls(frame, st.value)
                out.append(ast.Return(value=self._rename(frame, st.value)))
            else:
                self.fail(frame.src, st, type(st).__name__)
        return out

    def _loop_node(self, frame, st):
        """``for j in range(count)``: the loop variable one Python int for all lanes (not a row), the
        count per lane (each lane's iterations past its own count are masked off)"""
        it, var = st.iter, st.target
        if not (isinstance(var, ast.Name) and isinstance(it, ast.Call) and isinstance(it.func, ast.Name)
                and it.func.id == "range" and len(it.args) == 1 and not st.orelse):
            self.fail(frame.src, st, "a for loop other than `for name in range(count)`")
        inside = {id(n) for n in ast.walk(st)}
        if any(isinstance(n, ast.Name) and n.id == var.id and id(n) not in inside
               and not any(id(n) in {id(x) for x in ast.walk(f)} for f in ast.walk(frame.src.tree)
                           if isinstance(f, ast.For) and isinstance(f.target, ast.Name) and f.target.id == var.id)
               for n in ast.walk(frame.src.tree)):
            self.fail(frame.src, st, f"the loop variable {var.id!r} used outside its loop")
        if any(isinstance(n, ast.Name) and n.id == var.id and isinstance(n.ctx, ast.Store)
               for b in st.body for n in ast.walk(b)):
            self.fail(frame.src, st, f"an assignment to the loop variable {var.id!r}")
        self._no_helper_calls(frame, it.args[0])
        count = self._rename(frame, it.args[0])
        self.n_inline += 1
        name = f"j{self.n_inline}_"
        old = frame.ren.get(var.id)
        frame.ren[var.id] = ast.Name(id=name, ctx=ast.Load())
        body = self._flatten(frame, st.body)
        if old is None:
            del frame.ren[var.id]
        else:
            frame.ren[var.id] = old
        for n in _walk_body(body):
            if isinstance(n, (ast.Return, tuple)):
                self.fail(frame.src, st, "a return inside a loop")
        return ast.For(target=ast.Name(id=name, ctx=ast.Store()), iter=count, body=body, orelse=[])

    def _inline(self, frame, call, targets):
        from ._translate import _unify

        helper = self._callee(frame, call)
        hsrc = self.tr._source(helper)
        specs = [sp for (pid, _), sp in self.tr.specs.items() if pid == id(hsrc.py)]
        if not specs:
            self.fail(frame.src, call, "a helper the type inference did not see")
        htypes = {}
        for sp in specs:
            for n, t in list(sp.vars.items()) + list(zip(sp.params, sp.argtypes)):
                htypes[n] = _unify(htypes.get(n), t)
        ret_t = specs[0].ret
        self.n_inline += 1
        tag = f"h{self.n_inline}_"
        params = [a.arg for a in hsrc.tree.args.args]
        defaults = hsrc.tree.args.defaults
        args = list(call.args) + [copy.deepcopy(d) for d in defaults[len(defaults) - (len(params) - len(call.args)):]] \
            if len(call.args) < len(params) else list(call.args)
        if len(args) != len(params):
            self.fail(frame.src, call, "a helper call with the wrong number of arguments")
        stored = {n.id for n in ast.walk(hsrc.tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
        ren, pre = {}, []
        for name, a in zip(params, args):
            if htypes.get(name) == self.A:
                new = self._rename(frame, a)
                if not (isinstance(new, ast.Name) and new.id in self.arrays):
                    self.fail(frame.src, a, "an array argument that is not one of the kernel's arrays")
                ren[name] = new
                continue
            self._no_helper_calls(frame, a)
            new = self._rename(frame, a)
            if isinstance(new, ast.Constant) and name not in stored:
                ren[name] = new
            else:
                loc = tag + name
                self.types[loc] = htypes[name]
                ren[name] = ast.Name(id=loc, ctx=ast.Load())
                pre.append(ast.Assign(targets=[ast.Name(id=loc, ctx=ast.Store())], value=new))
        for name, t in htypes.items():
            if name not in ren:
                ren[name] = ast.Name(id=tag + name, ctx=ast.Load())
                self.types[tag + name] = t
        body = hsrc.tree.body
        returns = [n for n in ast.walk(hsrc.tree) if isinstance(n, ast.Return)]
        final = body[-1] if body and isinstance(body[-1], ast.Return) else None
        n_ret = len(ret_t) if isinstance(ret_t, tuple) else (0 if ret_t is None else 1)
        if returns != [final] and returns and n_ret == 1:
            # returns at the ends of branches (``if v < lo: return lo`` ...): the branches assign the
            # result instead (an if with assignments only is if-converted; no running flag)
            res = "ret__"
            one = _single_exit([st for st in body if not (isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant))],
                               res)
            if one is not None and res not in htypes:
                ren[res] = ast.Name(id=tag + res, ctx=ast.Load())
                self.types[tag + res] = ret_t
                final = ast.Return(value=ast.Name(id=res, ctx=ast.Load()))
                body, returns = one + [final], [final]
        if returns == [final] or not returns:
            # one return, the last statement: its value is assigned directly
            sub = _Frame(hsrc, ren, htypes, None, None, None)
            out = pre + self._flatten(sub, body[:-1] if final is not None else body)
            if final is not None and targets is not None:
                value = self._rename(sub, final.value)
                out += self._bind(frame, targets, value, n_ret, call)
            return out
        # several returns: a running flag and result rows of this call
        live = self._row(tag + "__live")
        self.types[tag + "__live"] = "bool"
        rets = [tag + f"__ret{j}" for j in range(max(1, n_ret))]
        for j, r in enumerate(rets):
            self.types[r] = ret_t[j] if isinstance(ret_t, tuple) else (ret_t or self.F)
        sub = _Frame(hsrc, ren, htypes, [self._row(r) for r in rets], live, None)
        sub.ret_names = rets
        out = pre + [("start", live)] + self._flatten(sub, body) + [("end", live)]
        if targets is not None:
            value = (ast.Tuple(elts=[ast.Name(id=r, ctx=ast.Load()) for r in rets], ctx=ast.Load()) if n_ret > 1
                     else ast.Name(id=rets[0], ctx=ast.Load()))
            out += self._bind(frame, targets, value, n_ret, call)
        _mark_returns(out, sub)
        return out

    def _bind(self, frame, targets, value, n_ret, call):
        """assignments of a helper's result ``value`` to the caller's ``targets``"""
        if isinstance(targets, ast.Tuple):
            if not (isinstance(value, ast.Tuple) and len(value.elts) == len(targets.elts)):
                self.fail(frame.src, call, "a tuple assignment of a helper result of another size")
            out = []
            for t, v in zip(targets.elts, value.elts):
                if not isinstance(t, ast.Name):
                    self.fail(frame.src, t, "a tuple target that is not a name")
                out.append(ast.Assign(targets=[self._rename(frame, t)], value=v))
            return out
        if isinstance(value, ast.Tuple):
            self.fail(frame.src, call, "a tuple result bound to one name")
        return [ast.Assign(targets=[self._rename(frame, targets)], value=value)]

    # -- which locals stay scalar (used in one lane loop only) ------------------------------------
    def _segments(self, body, out, seg):
        """assign a segment id to every simple statement and every condition (consecutive simple
        statements share one); returns the next id"""
        cur = None
        for st in body:
            if isinstance(st, ast.If) and self._inlineable(st):
                # if-converted in the lane loop of the statements around it: one segment with them; the
                # names it assigns keep rows (a segment's locals are stored without select)
                if cur is None:
                    cur = seg
                    seg += 1
                out.append((cur, st))
                self.if_assigned |= {n.id for n in ast.walk(st) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
            elif isinstance(st, ast.If):
                cur = None
                out.append((seg, st.test))
                seg += 1
                seg = self._segments(st.body, out, seg)
                seg = self._segments(st.orelse, out, seg)
            elif isinstance(st, ast.For):
                cur = None
                out.append((seg, st.iter))
                seg += 1
                seg = self._segments(st.body, out, seg)
            elif isinstance(st, tuple) or isinstance(st, ast.Return):
                cur = None
                out.append((seg, st))
                seg += 1
            else:
                if cur is None:
                    cur = seg
                    seg += 1
                out.append((cur, st))
        return seg

    def _segment_locals(self):
        items = []
        self.if_assigned = set()
        self._segments(self.body, items, 0)
        where = {}
        for seg, node in items:
            if isinstance(node, tuple):
                continue
            for n in ast.walk(node):
                if isinstance(n, ast.Name) and n.id in self.types:
                    where.setdefault(n.id, set()).add(seg)
        keep = {n for n, segs in where.items() if len(segs) == 1}
        keep -= {"v_" + k for k in self.inputs}
        keep -= {n for n in self.types if "__" in n}
        keep -= self.if_assigned
        # a loop: the names one iteration hands to the next (read before the body surely assigns them)
        # are rows; a name the body surely assigns before reading it and that nothing outside the loop
        # reads needs no select on the lanes past their count (``private``)
        for loop in (n for n in _walk_body(self.body) if isinstance(n, ast.For)):
            carried, assigned = set(), set()
            for st in loop.body:
                loads = {n.id for n in _walk_body([st]) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
                carried |= (loads & set(self.types)) - assigned
                if isinstance(st, ast.Assign) and isinstance(st.targets[0], ast.Name):
                    assigned.add(st.targets[0].id)
                elif not isinstance(st, ast.Assign):
                    carried |= {n.id for n in _walk_body([st]) if isinstance(n, ast.Name)
                                and isinstance(n.ctx, ast.Store)} - assigned
            inner = {id(n) for n in _walk_body(loop.body)}
            outside = {n.id for n in _walk_body(self.body) if isinstance(n, ast.Name) and id(n) not in inner}
            stored = {n.id for n in _walk_body(loop.body) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
            keep -= carried
            loop.private = (stored & assigned) - carried - outside
        return keep

    # -- emission ----------------------------------------------------------------------------------
    def _cell(self, row):
        """lane b of row ``row`` (the rows LANES apart: known distances, no alias checks; a signed index
        b + constant: LLVM proves it non-negative, drops numba's wraparound select and sees the distances,
        which an unsigned sum, that may wrap, hides from its dependence analysis)"""
        return f"F[b + {row * LANES}]"

    def _loop(self, lines, ind):
        """the head of a lane loop (a runtime trip count: a constant one is unrolled before LLVM's
        loop vectoriser sees it, and numba leaves the SLP vectoriser off)"""
        lines.append(f"{ind}for b in range(n):")
        if self.prelude is not None:
            lines.append(f"{ind}    {self.prelude}")
            self.prelude = None

    def _load_row(self, name):
        r = self._row(name)
        t = self.types[name]
        cell = self._cell(r)
        if t == "bool":
            return f"({cell} != 0.0)"
        # an int is loaded as the float it is stored as (exact): a float <-> int conversion stops the
        # vectoriser (AVX2 has none for 64-bit ints); indices and loop counts convert it where they need it
        return cell

    def _store_value(self, name, value):
        t = self.types[name]
        if t == "bool":
            return f"(1.0 if {value} else 0.0)"
        return f"float({value})"

    def _expr(self, e, seg_locals):
        return ast.unparse(self._expr_node(e, seg_locals))

    def _expr_node(self, e, seg_locals):
        """expression ``e`` in the block's rows. Ints are exact floats (``int(x)``: ``trunc(x) + 0.0``, the
        same value, +0.0 for -0.0); a conditional expression, ``and`` / ``or`` of conditions whose operands
        are safe to evaluate on every lane (``_speculable``) evaluate both sides and select (a lazy side
        is a conditional load: LLVM then leaves the loop scalar)"""
        gen = self

        class E(ast.NodeTransformer):
            def visit_Name(self, n):
                if n.id in gen.types and n.id not in seg_locals:
                    return ast.parse(gen._load_row(n.id), mode="eval").body
                return n

            def visit_Call(self, n):
                self.generic_visit(n)
                if isinstance(n.func, ast.Name) and n.func.id == "int" and len(n.args) == 1:
                    return ast.parse(f"(np.trunc({ast.unparse(n.args[0])}) + 0.0)", mode="eval").body
                return n

            def visit_IfExp(self, n):
                self.generic_visit(n)
                if _speculable(n.body) and _speculable(n.orelse) and _speculable(n.test):
                    return ast.Call(func=ast.Name(id="_sel", ctx=ast.Load()), args=[n.test, n.body, n.orelse],
                                    keywords=[])
                return n

            def visit_BoolOp(self, n):
                self.generic_visit(n)
                if all(_speculable(v) and gen._boolean(v) for v in n.values):
                    op = ast.BitAnd() if isinstance(n.op, ast.And) else ast.BitOr()
                    out = n.values[0]
                    for v in n.values[1:]:
                        out = ast.BinOp(left=out, op=op, right=v)
                    return out
                return n

            def visit_Subscript(self, n):
                self.generic_visit(n)
                if not (isinstance(n.value, ast.Name) and n.value.id in gen.arrays):
                    raise LaneFormError(f"an index into {ast.unparse(n.value)!r}")
                idx = _fold(n.slice)
                base = gen.arrays[n.value.id]
                if isinstance(idx, ast.Constant):
                    return ast.parse(gen._cell(base + idx.value), mode="eval").body
                # a computed index: clamped into the block (only lanes that discard it read out of range)
                row = f"min(max(int({base} + ({ast.unparse(idx)})), 0), F.shape[0] // {LANES} - 1) * {LANES}"
                return ast.parse(f"F[b + {row}]", mode="eval").body

        return E().visit(copy.deepcopy(e))

    def _boolean(self, e) -> bool:
        """whether the (emitted) expression ``e`` is a bool: ``&`` / ``|`` then mean ``and`` / ``or``"""
        if isinstance(e, ast.Compare) or (isinstance(e, ast.Constant) and isinstance(e.value, bool)):
            return True
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.Not):
            return True
        if isinstance(e, ast.BinOp) and isinstance(e.op, (ast.BitAnd, ast.BitOr)):
            return self._boolean(e.left) and self._boolean(e.right)
        if isinstance(e, ast.BoolOp):
            return all(self._boolean(v) for v in e.values)
        if isinstance(e, ast.Call):
            return _call_name(e) in ("isfinite", "isnan", "isinf", "bool")
        return isinstance(e, ast.Name) and self.types.get(e.id) == "bool"

    def _select(self, mask, value, old):
        """the store ``value if mask else old`` (emitted text); both sides evaluated (a select) when
        ``value`` is safe to evaluate on every lane"""
        if _speculable(ast.parse(value, mode="eval").body):
            return f"_sel({mask}, {value}, {old})"
        return f"{value} if {mask} else {old}"

    def emit(self, name: str) -> str:
        lines = [f"def {name}(F, n):"]
        self.defined = {"v_" + k for k in self.inputs}
        self._emit_block(self.body, lines, "    ", [], [self.live])
        return "\n".join(lines) + "\n"

    def _mask(self, masks, lives):
        terms = [f"({self._cell(r)} != 0.0)" for r in masks[-1:] + lives]
        return " & ".join(terms) if terms else "True"

    def _emit_block(self, body, lines, ind, masks, lives):
        """``body`` under the branch masks ``masks`` (rows) and running flags ``lives`` (rows). An ``if``
        with only assignments (and such ``if``s) inside is if-converted in the enclosing lane loop;
        any other (a return, a helper with several returns, a math call) gets its own lane loops,
        run only when some lane takes the branch"""
        run = []

        def flush():
            if not run:
                return
            self._loop(lines, ind)
            lines.append(f"{ind}    m = {self._mask(masks, lives)}")
            if masks:
                lines.append(f"{ind}    mb = {self._cell(masks[-1])} != 0.0")
            for st in run:
                self._emit_item(st, lines, ind + "    ", "m", "mb" if masks else None)
            run.clear()

        for st in body:
            if isinstance(st, ast.If) and self._inlineable(st):
                run.append(st)
            elif isinstance(st, ast.If):
                flush()
                self.n_inline += 1
                mt = self._row(f"__mask{self.n_inline}t")
                me = self._row(f"__mask{self.n_inline}e") if st.orelse else None
                # the masks of both branches, and whether any lane takes each (an or-reduction in the
                # loop: a call of a helper with the array would cost reference counting per branch)
                at, ae = f"any{self.n_inline}t", f"any{self.n_inline}e"
                lines.append(f"{ind}{at} = False")
                if me is not None:
                    lines.append(f"{ind}{ae} = False")
                self._loop(lines, ind)
                lines.append(f"{ind}    m = {self._mask(masks, lives)}")
                lines.append(f"{ind}    c = bool({self._expr(st.test, self.segment_locals)})")
                lines.append(f"{ind}    t = m & c")
                lines.append(f"{ind}    {self._cell(mt)} = 1.0 if t else 0.0")
                lines.append(f"{ind}    {at} |= t")
                if me is not None:
                    lines.append(f"{ind}    t = m & (not c)")
                    lines.append(f"{ind}    {self._cell(me)} = 1.0 if t else 0.0")
                    lines.append(f"{ind}    {ae} |= t")
                lines.append(f"{ind}if {at}:")
                n0 = len(lines)
                self._emit_block(st.body, lines, ind + "    ", masks + [mt], lives)
                if len(lines) == n0:
                    lines.append(f"{ind}    pass")
                if me is not None:
                    lines.append(f"{ind}if {ae}:")
                    n0 = len(lines)
                    self._emit_block(st.orelse, lines, ind + "    ", masks + [me], lives)
                    if len(lines) == n0:
                        lines.append(f"{ind}    pass")
            elif isinstance(st, ast.For):
                flush()
                self._emit_loop(st, lines, ind, masks, lives)
            elif isinstance(st, tuple):
                flush()
                kind, live = st
                if kind == "start":  # a helper with several returns: its lanes start where the caller runs
                    self._loop(lines, ind)
                    lines.append(f"{ind}    {self._cell(live)} = 1.0 if ({self._mask(masks, lives)}) else 0.0")
                    lives = lives + [live]
                else:
                    lives = [x for x in lives if x != live]
            elif isinstance(st, ast.Return):
                flush()
                frame = getattr(st, "frame", None)
                live = self.live if frame is None else frame.live_row
                rets = [self.ret] if frame is None else frame.ret_rows
                names = ["__ret"] if frame is None else frame.ret_names
                vals = st.value.elts if isinstance(st.value, ast.Tuple) and len(rets) > 1 else [st.value]
                self._loop(lines, ind)
                lines.append(f"{ind}    m = {self._mask(masks, lives)}")
                for r, nm, v in zip(rets, names, vals):
                    val = self._expr(v, self.segment_locals)
                    sv = f"float({val})" if frame is None else self._store_value(nm, val)
                    lines.append(f"{ind}    {self._cell(r)} = {self._select('m', sv, self._cell(r))}")
                lines.append(f"{ind}    {self._cell(live)} = {self._select('m', '0.0', self._cell(live))}")
            else:
                run.append(st)
        flush()

    def _emit_loop(self, st, lines, ind, masks, lives):
        """a loop whose count may differ per lane: run to the block's largest count, each iteration's
        stores masked by ``j < count`` of the lane (a mask row, as a branch's); the lanes past their
        count keep every value the loop hands on (``_segment_locals``)"""
        self.n_inline += 1
        k = self.n_inline
        cnt, mj = self._row(f"__count{k}"), self._row(f"__mask{k}j")
        top, j = f"top{k}", st.target.id
        lines.append(f"{ind}{top} = 0")
        self._loop(lines, ind)
        lines.append(f"{ind}    m = {self._mask(masks, lives)}")
        lines.append(f"{ind}    c = int({self._expr(st.iter, self.segment_locals)}) if m else 0")
        lines.append(f"{ind}    {self._cell(cnt)} = float(c)")
        lines.append(f"{ind}    {top} = max({top}, c)")
        self.defined |= {n.id for n in _walk_body(st.body) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)
                         and n.id not in st.private}
        lines.append(f"{ind}for {j} in range({top}):")
        # the iteration's mask row, stored by the body's first lane loop before it reads it
        self.prelude = f"{self._cell(mj)} = 1.0 if {j} < {self._cell(cnt)} else 0.0"
        self._emit_block(st.body, lines, ind + "    ", masks + [mj], lives)
        if self.prelude is not None:
            self._loop(lines, ind + "    ")

    _CHEAP = {"abs", "min", "max", "int", "float", "bool", "isfinite", "isnan", "isinf"}

    def _inlineable(self, st) -> bool:
        """an ``if`` that only assigns (no return, no helper call left, no computed index, only cheap calls)"""
        for n in ast.walk(st):
            if isinstance(n, (ast.Return, tuple)):
                return False
            if isinstance(n, ast.stmt) and not isinstance(n, (ast.If, ast.Assign)):
                return False
            if isinstance(n, ast.Call):
                if _call_name(n) not in self._CHEAP:
                    return False
            if isinstance(n, ast.Subscript) and not isinstance(_fold(n.slice), ast.Constant):
                return False
        return all(not isinstance(x, tuple) for x in st.body + st.orelse)

    def _emit_item(self, st, lines, ind, mexpr, bexpr):
        """an assignment or an if-converted ``if`` inside a lane loop: ``mexpr`` the lane's mask for
        array stores, ``bexpr`` the branch mask for locals (None: not in a branch)"""
        if not isinstance(st, ast.If):
            self._emit_simple(st, lines, ind, mexpr, bexpr)
            return
        self.n_inline += 1
        c = f"c{self.n_inline}"
        lines.append(f"{ind}{c} = bool({self._expr(st.test, self.segment_locals)})")
        for body, cond in ((st.body, c), (st.orelse, f"(not {c})")):
            if not body:
                continue
            mt, bt = f"{mexpr} & {cond}", cond if bexpr is None else f"{bexpr} & {cond}"
            for x in body:
                self._emit_item(x, lines, ind, f"({mt})", f"({bt})")

    def _emit_simple(self, st, lines, ind, mexpr="m", bexpr=None):
        """one assignment in a lane loop. A local's row keeps its old value only where a branch is not
        taken and an earlier assignment may have set it (the lanes that returned never read their
        locals again: no select for them); an array element keeps it on every lane not running here"""
        (tgt,) = st.targets
        val = self._expr(st.value, self.segment_locals)
        if isinstance(tgt, ast.Name):
            if tgt.id in self.segment_locals:
                lines.append(f"{ind}{tgt.id} = {val}")
                return
            cell = self._cell(self._row(tgt.id))
            if bexpr is not None and tgt.id in self.defined:
                lines.append(f"{ind}{cell} = {self._select(bexpr, self._store_value(tgt.id, val), cell)}")
            else:
                lines.append(f"{ind}{cell} = {self._store_value(tgt.id, val)}")
            self.defined.add(tgt.id)
            return
        cell = self._expr(tgt, self.segment_locals)
        lines.append(f"{ind}{cell} = {self._select(mexpr, f'float({val})', cell)}")


def _mark_returns(body, frame):
    """the returns of an inlined helper (not those of helpers it inlined in turn) leave ``frame``"""
    for st in body:
        if isinstance(st, ast.Return) and not hasattr(st, "frame"):
            st.frame = frame
        elif isinstance(st, ast.If):
            _mark_returns(st.body, frame)
            _mark_returns(st.orelse, frame)


def _ends_in_return(body) -> bool:
    """whether every path through the statements ``body`` ends in a return"""
    if not body:
        return False
    last = body[-1]
    return isinstance(last, ast.Return) or (isinstance(last, ast.If) and _ends_in_return(last.body)
                                            and _ends_in_return(last.orelse))


def _single_exit(body, res):
    """``body`` (a helper's statements, every path ending in a return) with each return replaced by an
    assignment to the name ``res``: the statements after an ``if`` whose one branch returns move into its
    other branch. None when a return sits elsewhere (inside a loop, before the end of a branch that
    falls through)"""
    out = []
    for i, st in enumerate(body):
        if isinstance(st, ast.Return):
            if i != len(body) - 1 or st.value is None:
                return None
            out.append(ast.copy_location(ast.Assign(targets=[ast.Name(id=res, ctx=ast.Store())], value=st.value), st))
            return out
        if not any(isinstance(n, ast.Return) for n in ast.walk(st)):
            out.append(st)
            continue
        if not isinstance(st, ast.If):
            return None
        rest = body[i + 1:]
        tb, eb = list(st.body), list(st.orelse)
        te, ee = _ends_in_return(tb), _ends_in_return(eb)
        if te and not ee:
            eb += rest
        elif ee and not te:
            tb += rest
        elif not (te and ee and not rest):
            return None
        tb, eb = _single_exit(tb, res), _single_exit(eb, res)
        if tb is None or eb is None:
            return None
        out.append(ast.copy_location(ast.If(test=st.test, body=tb, orelse=eb), st))
        return out
    return None


def _call_name(call) -> str:
    """the called function's name of ``call`` (``math.tanh(x)`` and ``tanh(x)``: "tanh"; "" for another callee)"""
    f = call.func
    return f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")


_SPECULABLE_CALLS = {"abs", "min", "max", "float", "bool", "isfinite", "isnan", "isinf", "trunc", "sqrt", "_sel"}


def _speculable(e) -> bool:
    """whether the emitted expression ``e`` may be evaluated on every lane: arithmetic (no exception under
    numpy's error model), cheap intrinsics and loads (every computed row is clamped into the block); a
    call such as ``tanh`` stays under its mask"""
    if isinstance(e, ast.Subscript):
        return True
    if isinstance(e, ast.Call) and _call_name(e) not in _SPECULABLE_CALLS:
        return False
    if isinstance(e, (ast.Lambda, ast.Await, ast.Yield, ast.NamedExpr)):
        return False
    return all(_speculable(c) for c in ast.iter_child_nodes(e))


def _walk_body(body):
    """every node of the statements ``body`` (the generated ifs and loops included; the markers of a
    helper's returns yielded as they are)"""
    for st in body:
        if isinstance(st, tuple):
            yield st
        elif isinstance(st, ast.If):
            yield st
            yield from ast.walk(st.test)
            yield from _walk_body(st.body)
            yield from _walk_body(st.orelse)
        elif isinstance(st, ast.For):
            yield st
            yield from ast.walk(st.target)
            yield from ast.walk(st.iter)
            yield from _walk_body(st.body)
        else:
            yield from ast.walk(st)


def _fold(e):
    """a constant integer expression (``0 + 1``, from an inlined helper's offset) as a constant"""
    if all(isinstance(n, (ast.Constant, ast.BinOp, ast.UnaryOp, ast.operator, ast.unaryop)) for n in ast.walk(e)):
        v = eval(compile(ast.Expression(body=e), "<index>", "eval"))  # noqa: S307 - integer literals only
        if isinstance(v, int):
            return ast.Constant(value=v)
    return e


def lane_form(kernel, name: str, arrays: dict, home: int):
    """(source, rows, inputs, result row, running-flag row) of the lane form of ``kernel``

    ``name``: the generated function's name; ``arrays``: the kernel's array parameters -> their first
    row in the block; ``home``: the first row of the kernel's own rows (scalar arguments, locals,
    masks); ``rows``: the number of rows from ``home`` it uses; ``inputs``: scalar argument -> row.
    Raises :class:`LaneFormError` for a kernel outside the subset.
    """
    g = _LaneGen(kernel, arrays, home)
    src = g.emit(name)
    return src, g.next_row - home, dict(g.inputs), g.ret, g.live
