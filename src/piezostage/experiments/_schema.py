"""The toolkit of the suite's TOML schema (pydantic): a strict table, unit-converting types, lists of
known names, override tables derived from a parameter dataclass, and one sentence per validation
error that names the key as the user wrote it, the rule and the value received.

Declarations live in :mod:`piezostage.experiments.config`; nothing here knows a key of the suite.
"""

import dataclasses
import math
import types
import typing
from typing import Annotated, Any, Literal, Union

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, create_model

from ..errors import ConfigError, PiezostageError

__all__ = ["Rule", "Table", "Um", "Deg", "as_tuple", "names", "checked_by", "overrides", "set_values", "message"]


class Rule(ValueError):
    """a broken rule; ``{where}`` in the message is replaced by the key's path"""


class Table(BaseModel):
    """a TOML table: unknown keys are an error, values keep their TOML type (no "1" -> 1, no
    1.0 -> 1, no true -> 1), no NaN or inf; defaults pass through the same conversions as input"""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False,
                              validate_default=True)

    def to_dict(self) -> dict:
        """the table as TOML keys and units (None values left out)"""
        return self.model_dump(mode="json", by_alias=True, exclude_none=True)


def Um(**limits):
    """a length given in micrometres (limits in um), held in metres"""
    return Annotated[float, Field(**limits), AfterValidator(lambda v: v / 1e6),
                     PlainSerializer(lambda v: v * 1e6, return_type=float)]


#: an angle given in degrees, held in radians
Deg = Annotated[float, AfterValidator(math.radians), PlainSerializer(math.degrees, return_type=float)]


def as_tuple(v):
    return tuple(v) if isinstance(v, list) else v


def names(what: str, plural: str, known):
    """a TOML list of distinct names out of ``known()`` (called at validation time), held as a tuple"""

    def check(values):
        allowed = tuple(known())
        seen = []
        for n in values:
            if n not in allowed:
                raise Rule(f"unknown {what} {n!r} in {{where}}; known {plural}: {', '.join(allowed)}")
            if n in seen:
                raise Rule(f"{{where}} lists {what} {n!r} twice")
            seen.append(n)
        return values

    return Annotated[tuple[str, ...], BeforeValidator(as_tuple), Field(min_length=1), AfterValidator(check)]


def checked_by(cls, name: str):
    """validate one field value by building ``cls`` with it (the dataclass's own range rules)"""

    def check(v):
        try:
            cls(**{name: v})
        except PiezostageError as exc:  # "realism.delay_samples must be ..." -> "{where} must be ..."
            first, _, rest = str(exc).partition(" ")
            raise Rule(f"{{where}} {rest}" if first.endswith(name) else f"{{where}}: {exc}") from None
        return v

    return AfterValidator(check)


def overrides(cls, special: dict) -> type:
    """a table of optional overrides of the dataclass ``cls``'s fields (TOML types from its hints)"""
    hints = typing.get_type_hints(cls)
    fields = {}
    for f in dataclasses.fields(cls):
        if f.name in special:
            tp = special[f.name]
        else:
            tp = hints[f.name]
            if typing.get_origin(tp) is tuple:
                tp = Annotated[tp, BeforeValidator(as_tuple)]
            tp = Annotated[tp, checked_by(cls, f.name)]
        fields[f.name] = (tp | None, None)
    return create_model(f"{cls.__name__}Overrides", __base__=Table, **fields)


def set_values(table: BaseModel) -> dict:
    """field -> value of the keys the user gave (defaults left out)"""
    return {k: getattr(table, k) for k in type(table).model_fields if k in table.model_fields_set}


# ------------------------------------------------------------------------------------------------
# validation errors as sentences
# ------------------------------------------------------------------------------------------------
def _show(v) -> str:
    return f"{v!r} ({type(v).__name__})"


def _num(v) -> str:
    return f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else repr(v)


def _strip(tp):
    """the type under Annotated / Optional wrappers"""
    while True:
        if typing.get_origin(tp) is Annotated:
            tp = typing.get_args(tp)[0]
            continue
        if typing.get_origin(tp) in (Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp


def _tag_member(union, tag):
    """the member of a discriminated union whose Literal field holds ``tag``"""
    for m in typing.get_args(union):
        if isinstance(m, type) and issubclass(m, BaseModel):
            for f in m.model_fields.values():
                if typing.get_origin(f.annotation) is Literal and tag in typing.get_args(f.annotation):
                    return m
    return Any


def _walk(root, loc: tuple) -> tuple[list, Any]:
    """follow an error location through the schema: (the path as the user wrote it, without union
    tags and dict-key markers, and the type found at its end)"""
    tp, shown, i = root, [], 0
    while i < len(loc):
        part = loc[i]
        tp = _strip(tp)
        origin = typing.get_origin(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            field = next((f for n, f in tp.model_fields.items() if (f.alias or n) == part), None)
            tp = Any if field is None else (Annotated[(field.annotation, *field.metadata)] if field.metadata
                                            else field.annotation)
            shown.append(part)
        elif origin in (Union, types.UnionType):  # a discriminated union: the part is the tag
            tp = _tag_member(tp, part)
        elif origin in (tuple, list):
            args = typing.get_args(tp)
            tp = args[0] if len(args) == 2 and args[1] is Ellipsis else (
                args[part] if isinstance(part, int) and part < len(args) else Any)
            shown.append(part)
        elif origin is dict:
            key_error = i + 1 < len(loc) and loc[i + 1] == "[key]"
            tp = typing.get_args(tp)[0 if key_error else 1]
            shown.append(part)
            i += key_error
        else:
            shown.append(part)
            tp = Any
        i += 1
    return shown, _strip(tp)


def _where(shown: list, data, *, table: bool) -> str:
    """the path as a reader finds it in the file: 'the config file (top level)', '[plant.realism]'
    (a table), 'study.fs_hz' (a value), "experiment 'multi'.reference" (an element of an array of
    tables, named by its ``name`` key; "[[experiment]] #3" when it has none)"""
    if not shown:
        return "the config file (top level)"
    out, node, section = "", data, True
    for i, p in enumerate(shown):
        if isinstance(p, int):
            node = node[p] if isinstance(node, list) and p < len(node) else None
            if isinstance(node, dict) and i > 0:  # an array of tables
                head, _, key = out.rpartition(".")
                label = (f"{key} {node['name']!r}" if isinstance(node.get("name"), str) else f"[[{key}]] #{p + 1}")
                out = f"{head}.{label}" if head else label
                section = False
            else:
                out += f"[{p}]"
        else:
            node = node.get(p) if isinstance(node, dict) else None
            out = f"{out}.{p}" if out else str(p)
    return f"[{out}]" if table and section else out


def _allowed(tp) -> str:
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return ", ".join(f.alias or n for n, f in tp.model_fields.items())
    if typing.get_origin(tp) is Literal:
        return ", ".join(map(str, typing.get_args(tp)))
    return "?"


_BOUNDS = {"greater_than": ("gt", ">"), "greater_than_equal": ("ge", ">="), "less_than": ("lt", "<"),
           "less_than_equal": ("le", "<=")}
_EXPECTED = {"float_type": "a number", "int_type": "an integer", "string_type": "a string",
             "bool_type": "true or false", "tuple_type": "a list", "list_type": "a list",
             "dict_type": "a table (key = value pairs)", "model_type": "a table (key = value pairs)",
             "model_attributes_type": "a table (key = value pairs)", "finite_number": "finite"}


def message(err: dict, data, root) -> str:
    """one sentence for an error of ``root.model_validate(data)``: the key as the user wrote it,
    the rule and the value received"""
    kind, loc, value, ctx = err["type"], tuple(err["loc"]), err.get("input"), err.get("ctx") or {}
    if kind in ("value_error", "assertion_error"):
        exc = ctx.get("error")
        if isinstance(exc, ConfigError):  # a rule that states its own place
            return str(exc)
        where = _where(_walk(root, loc)[0], data, table=False)
        return str(exc).replace("{where}", where) if isinstance(exc, Rule) else f"{where}: {exc}"
    if kind == "extra_forbidden":
        shown, tp = _walk(root, loc[:-1])
        return f"unknown key {loc[-1]!r} in {_where(shown, data, table=True)}; allowed keys: {_allowed(tp)}"
    if loc and loc[-1] == "[key]":  # a table key outside its Literal
        shown, tp = _walk(root, loc[:-2])
        return (f"unknown key {loc[-2]!r} in {_where(shown, data, table=True)}; allowed keys: "
                f"{_allowed(_strip(typing.get_args(tp)[0]))}")
    if kind == "missing":
        shown, tp = _walk(root, loc[:-1])
        if isinstance(loc[-1], int) and typing.get_origin(tp) is tuple:  # a fixed-length list too short
            return f"{_where(shown, data, table=False)} must be a list of {len(typing.get_args(tp))} values, got {_show(value)}"
        return f"{_where(shown, data, table=True)} is missing the required key {loc[-1]!r}"
    shown, tp = _walk(root, loc)
    where = _where(shown, data, table=False)
    if kind == "union_tag_not_found":
        return f"{_where(shown, data, table=True)} is missing the required key {ctx.get('discriminator', '').strip(chr(39))!r}"
    if kind == "union_tag_invalid":
        return (f"{where}.{ctx.get('discriminator', '').strip(chr(39))} must be one of {ctx.get('expected_tags')}; "
                f"got {ctx.get('tag')!r}")
    if kind == "literal_error":
        return f"{where} must be one of {str(ctx.get('expected', '')).replace(' or ', ', ')}; got {value!r}"
    if kind in _BOUNDS:
        key, op = _BOUNDS[kind]
        return f"{where} must be {op} {_num(ctx.get(key))}, got {_num(value)}"
    item = typing.get_args(tp)[0] if typing.get_origin(tp) in (tuple, list) and typing.get_args(tp) else None
    array_of_tables = isinstance(_strip(item), type) and issubclass(_strip(item), BaseModel)
    if kind in ("too_short", "too_long"):
        n = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        if array_of_tables and kind == "too_short":
            return f"the config needs at least {n} [[{shown[-1]}]] table{'s' if n != 1 else ''}"
        rule = "a non-empty list" if kind == "too_short" and n == 1 else (
            f"a list of at least {n} items" if kind == "too_short" else f"a list of at most {n} items")
        return f"{where} must be {rule}, got {_show(value)}"
    if kind in _EXPECTED:
        rule = f"a list of [[{shown[-1]}]] tables" if array_of_tables else _EXPECTED[kind]
        return f"{where} must be {rule}, got {_show(value)}"
    return f"{where}: {err.get('msg', kind)}, got {_show(value)}"
