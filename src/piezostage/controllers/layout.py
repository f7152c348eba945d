"""The index layout of a kernel's packed parameter or state vector, declared once.

A controller kernel reads its parameters ``p`` and keeps its state ``s`` in flat float64 arrays
(``controllers.base``); the meaning of every slot is its *layout*. One :class:`Layout` object per
vector is the only place the layout is written:

* it binds the module constants the numba kernel indexes with (``_DT = 0``, ``_MODE = 1``, ...:
  plain module-level integers, which numba freezes into the compiled code);
* the C export (``deploy.c_export``) emits the same layout as a C enum (``P_DT = 0, ...``) and
  translates the kernel's ``p[_DT]`` to ``p[P_DT]``.

Declaration, in the family's module (fields in storage order; ``NAME:n`` reserves n consecutive
slots starting at ``_NAME``; ``tail`` names the index where variable-length data starts, e.g. a
gain table, and equals the fixed size)::

    PARAMS = Layout("DT KP KI KD UMIN UMAX", c_prefix="P_", tail="TAB", bind=globals())
    STATE = Layout("I UP N R0:3", c_prefix="S_", bind=globals())
    # the kernel uses p[_KP], s[_R0 + 2], p[_TAB + 2 * k]; STATE.size == 6

To add a field, add its name to the string (anywhere: the indices after it move, the kernel and
the C follow) and use ``_NAME`` in the kernel and in the gain set's ``pack()``.
:meth:`Layout.extend` builds a layout that continues another (B3's parameters are B2's plus the
inverse Prandtl-Ishlinskii operator).
"""

from __future__ import annotations

import keyword
import re

from ..errors import ParameterError

__all__ = ["Layout"]

_FIELD = re.compile(r"([A-Za-z][A-Za-z0-9_]*)(?::(\d+))?\Z")


class Layout:
    """Named slots of a flat float64 vector (see the module docstring).

    ``fields``: whitespace-separated ``NAME`` or ``NAME:n`` tokens in storage order (or a sequence of
    them). ``c_prefix``: prefix of the C enum names ("P_" for parameters, "S_" for state).
    ``tail``: optional name of the first index after the fixed fields (variable-length data).
    ``bind``: a module namespace (``globals()``) to bind ``prefix + NAME = index`` in.

    ``base``: the layout this one continues (see :meth:`extend`).
    """

    __slots__ = ("fields", "index", "width", "size", "tail", "c_prefix", "prefix", "module", "base")

    def __init__(self, fields, *, c_prefix: str = "P_", tail: str | None = None, bind: dict | None = None,
                 prefix: str = "_", base: "Layout | None" = None):
        tokens = fields.split() if isinstance(fields, str) else list(fields)
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", c_prefix or "") and c_prefix != "":
            raise ParameterError(f"c_prefix must be a C identifier prefix such as 'P_', got {c_prefix!r}")
        self.c_prefix = c_prefix
        self.prefix = prefix
        self.base = base
        index, width = ({}, {}) if base is None else (dict(base.index), dict(base.width))
        at = 0 if base is None else base.size
        for tok in tokens:
            m = _FIELD.match(str(tok))
            if m is None:
                raise ParameterError(f"layout field must be NAME or NAME:n (a letter, then letters, digits or '_'), "
                                     f"got {tok!r}")
            name, n = m.group(1), int(m.group(2) or 1)
            if n < 1:
                raise ParameterError(f"layout field {name!r} must have at least one slot, got {n}")
            if name in index:
                raise ParameterError(f"layout field {name!r} is declared twice")
            index[name] = at
            width[name] = n
            at += n
        if tail is not None:
            if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", tail) or tail in index:
                raise ParameterError(f"layout tail must be a new field name, got {tail!r}")
        self.fields = tuple(index)
        self.index = index
        self.width = width
        self.size = at
        self.tail = tail
        self.module = None
        if bind is not None:
            self.bind(bind)

    # -- the kernel's Python constants -----------------------------------------------------------
    def constants(self) -> dict:
        """{python name: index} of every field (and the tail) this layout binds"""
        out = {self.prefix + n: i for n, i in self.index.items()}
        if self.tail is not None:
            out[self.prefix + self.tail] = self.size
        return out

    def bind(self, namespace: dict) -> "Layout":
        """bind ``prefix + NAME = index`` in ``namespace`` (a module's ``globals()``); a name already
        bound to another value is an error (two layouts, or a layout and a constant, would clash)"""
        for name, idx in self.constants().items():
            if not name.isidentifier() or keyword.iskeyword(name):
                raise ParameterError(f"layout constant {name!r} is not a Python identifier")
            old = namespace.get(name, idx)
            if not (isinstance(old, int) and old == idx):
                raise ParameterError(f"layout constant {name} = {idx} clashes with {name} = {old!r} already bound in "
                                     f"{namespace.get('__name__', 'the namespace')}")
            namespace[name] = idx
        self.module = namespace.get("__name__")
        return self

    def extend(self, fields, *, tail: str | None = None, bind: dict | None = None) -> "Layout":
        """a layout that continues this one: its fields, then ``fields`` (same C prefix)

        ``tail``, ``bind``: as for :class:`Layout`.
        """
        return Layout(fields, c_prefix=self.c_prefix, tail=tail, bind=bind, prefix=self.prefix, base=self)

    def __getitem__(self, name: str) -> int:
        if name == self.tail:
            return self.size
        return self.index[name]

    def __contains__(self, name) -> bool:
        return name in self.index or (name is not None and name == self.tail)

    def __len__(self) -> int:
        return self.size

    def field_of(self, python_name: str) -> str | None:
        """the field (or tail) a Python constant name such as ``_DT`` stands for, or None

        ``python_name``: the constant's name.
        """
        if not python_name.startswith(self.prefix):
            return None
        name = python_name[len(self.prefix):]
        return name if name in self else None

    # -- C -------------------------------------------------------------------------------------
    def c_name(self, name: str) -> str:
        """C enum name of field ``name`` (``c_prefix + name``)"""
        if name not in self:
            raise KeyError(name)
        return self.c_prefix + name

    def c_enum(self, indent: str = "    ") -> str:
        """the body of a C ``enum { ... }`` with every field (a multi-slot field gives its first index)

        ``indent``: the indentation of each line.
        """
        items = [f"{indent}{self.c_prefix}{n} = {i}" + ("" if self.width[n] == 1 else f"  /* {self.width[n]} slots */")
                 for n, i in self.index.items()]
        if self.tail is not None:
            items.append(f"{indent}{self.c_prefix}{self.tail} = {self.size}  /* variable-length data from here */")
        out = []
        for k, item in enumerate(items):
            code, _, comment = item.partition("  /*")
            sep = "," if k < len(items) - 1 else ""
            out.append(code + sep + (f"  /*{comment}" if comment else ""))
        return "\n".join(out)

    def __repr__(self):
        parts = " ".join(n if self.width[n] == 1 else f"{n}:{self.width[n]}" for n in self.fields)
        tail = f", tail={self.tail!r}" if self.tail else ""
        return f"Layout({parts!r}, c_prefix={self.c_prefix!r}{tail})"
