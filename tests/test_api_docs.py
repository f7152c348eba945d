"""Every public function's and class's parameters are documented: each parameter of every name in a
public ``__all__`` (functions, classes, their public methods) is named in its docstring, or, for a
dataclass field, carries an attribute docstring or a ``#:`` comment in the class body."""

import ast
import dataclasses
import importlib
import inspect
import re
import textwrap

import pytest

PUBLIC = ["piezostage", "piezostage.controllers", "piezostage.identification", "piezostage.models",
          "piezostage.models.hysteresis", "piezostage.observers", "piezostage.signals", "piezostage.simulation",
          "piezostage.scale", "piezostage.deploy", "piezostage.analysis", "piezostage.experiments",
          "piezostage.reports", "piezostage.io", "piezostage.testing", "piezostage.learning", "piezostage.tuning"]


def _field_docs(cls) -> set:
    """names of the fields documented in the class body (attribute docstring, ``#:`` or trailing comment)"""
    names = set()
    for klass in cls.__mro__:
        if klass is object:
            continue
        try:
            src = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        lines = src.splitlines()
        body = ast.parse(src).body[0].body
        for i, node in enumerate(body):
            if not isinstance(node, ast.AnnAssign) or not isinstance(node.target, ast.Name):
                continue
            nxt = body[i + 1] if i + 1 < len(body) else None
            doc_after = isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant) \
                and isinstance(nxt.value.value, str)
            line = lines[node.lineno - 1]
            above = lines[node.lineno - 2].strip() if node.lineno >= 2 else ""
            if doc_after or "#" in line or above.startswith("#:"):
                names.add(node.target.id)
    return names


def _mentions(doc: str, name: str) -> bool:
    return re.search(r"(?<![A-Za-z0-9_])" + re.escape(name) + r"(?![A-Za-z0-9_])", doc) is not None


def _targets():
    seen = set()
    for modname in PUBLIC:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if id(obj) in seen or not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            seen.add(id(obj))
            qual = f"{obj.__module__}.{obj.__qualname__}"
            if inspect.isfunction(obj):
                yield qual, obj, obj.__doc__ or "", set()
                continue
            if issubclass(obj, BaseException):
                continue
            # a class inherits its bases' documentation of shared options (the estimators' common options)
            doc = "\n".join((k.__doc__ or "") + "\n" + ((k.__init__.__doc__ or "") if "__init__" in k.__dict__ else "")
                            for k in obj.__mro__ if k is not object)
            fields = _field_docs(obj) if dataclasses.is_dataclass(obj) else set()
            if "__init__" in obj.__dict__ or dataclasses.is_dataclass(obj):
                yield qual, obj, doc, fields
            for mname, m in obj.__dict__.items():
                f = m.__func__ if isinstance(m, (classmethod, staticmethod)) else m
                if mname.startswith("_") or not inspect.isfunction(f):
                    continue
                # an override inherits the documentation of the method it overrides
                inherited = "\n".join(getattr(getattr(k, mname, None), "__doc__", None) or "" for k in obj.__mro__[1:])
                yield f"{qual}.{mname}", f, (f.__doc__ or "") + "\n" + inherited, set()


def _resolve(obj, dotted):
    """the object a docstring reference names (dotted from the package, or a name in obj's module)"""
    mod = importlib.import_module(obj.__module__)
    if "." not in dotted:
        return getattr(mod, dotted, None)
    modname, _, name = dotted.lstrip("~").rpartition(".")
    try:
        return getattr(importlib.import_module(modname), name)
    except (ImportError, AttributeError):
        return None


def _by_reference(obj, doc) -> set:
    """names documented by reference: "every keyword the same" as :func:`f` (f's documented parameters),
    "the :class:`C` parameter of the same name" (C's documented fields)"""
    names = set()
    for m in re.finditer(r":func:`~?([\w.]+)` \(every keyword the same\)", doc):
        f = _resolve(obj, m.group(1))
        if f is not None and f is not obj:
            sig = inspect.signature(f)
            fdoc = f.__doc__ or ""
            names |= {p for p in sig.parameters if p not in _undocumented(f, fdoc, set())}
    for m in re.finditer(r"the :class:`~?([\w.]+)` parameter of the same name", doc):
        c = _resolve(obj, m.group(1))
        if c is not None and dataclasses.is_dataclass(c):
            names |= _field_docs(c)
    return names


def _undocumented(obj, doc, fields):
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    bad = [p.name for p in sig.parameters.values()
           if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
           and p.name not in fields and not _mentions(doc, p.name)]
    if bad:
        ref = _by_reference(obj, doc)
        bad = [b for b in bad if b not in ref]
    return bad


def test_every_public_parameter_is_documented():
    missing = {q: bad for q, obj, doc, fields in _targets() if (bad := _undocumented(obj, doc, fields))}
    assert not missing, "undocumented parameters:\n" + "\n".join(f"  {q}: {', '.join(b)}" for q, b in missing.items())


def test_the_scan_sees_the_api_and_catches_a_gap():
    targets = list(_targets())
    assert len(targets) > 200
    def f(documented, forgotten):
        """``documented`` is named here"""
    assert _undocumented(f, f.__doc__, set()) == ["forgotten"]

    @dataclasses.dataclass(frozen=True)
    class P:
        a: float = 1.0
        """the a"""
        b: float = 2.0  # the b
        c: float = 3.0
    assert _undocumented(P, "", _field_docs(P)) == ["c"]
