"""What every piezostage FMU shares: its variables, ``modelDescription.xml``, the generated ``model.h`` /
``model.c`` behind ``c/fmi2_wrapper.c``, the build with the system C compiler and the zip archive.

An FMU is described by a list of :class:`Var` (value references are assigned per FMI type in list
order) and the C of its model: extra declarations and the bodies of ``model_init`` and ``model_step``
(see ``c/fmi2_wrapper.c`` for the interface). :func:`build_fmu` writes the archive::

    modelDescription.xml
    binaries/<platform>/<modelIdentifier>.<so|dylib|dll>
    sources/fmi2_wrapper.c  model.h  model.c  fmi2Functions.h ...  (+ the model's own C files)

The GUID is a hash of the model description and the sources, so an identical export gives an
identical GUID.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import platform
import re
import shutil
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..._version import __version__
from ...errors import ParameterError
from ...controllers._translate import c_literal
from ..base import DeployError
from ..c_build import CFLAGS, _compile, find_compiler

__all__ = ["Var", "FMUExport", "build_fmu", "platform_folder", "unit_definition", "is_unit", "c_ident", "dataclass_vars"]

_C_DIR = Path(__file__).with_name("c")
#: the FMI headers (Modelica Association, 2-clause BSD, vendored unchanged) and the wrapper
STATIC_SOURCES = ("fmi2_wrapper.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
_TYPES = ("Real", "Integer", "Boolean", "String")
_SETTABLE = {"input": 2, "parameter": 1}
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,62}\Z")


@dataclass(frozen=True, slots=True)
class Var:
    """One FMI scalar variable."""

    name: str
    type: str
    """"Real", "Integer", "Boolean" or "String" """
    causality: str
    """"input", "output", "parameter" (settable before initialisation ends) or "calculatedParameter"
    (read-only) """
    variability: str
    """"discrete", "continuous" (outputs, inputs), "fixed" (parameters)"""
    value: object
    """the start value (inputs, parameters) or the value before initialisation (the others)"""
    description: str = ""
    unit: str = ""
    vr: int = -1
    c_name: str = ""
    """the C macro of its value reference (VR_...)"""

    @property
    def has_start(self) -> bool:
        return self.causality in ("input", "parameter")


@dataclass(frozen=True, slots=True)
class FMUExport:
    """What an FMU export wrote."""

    path: Path
    """the .fmu archive"""
    model_identifier: str
    guid: str
    kind: str
    """"controller" or "plant" """
    fs: float
    """the fixed communication rate [Hz] (step size 1/fs)"""
    variables: tuple
    """the variables (:class:`Var`) with their value references"""
    platform: str
    """the binaries/ folder built ("linux64", "darwin64", "win64")"""

    def var(self, name: str) -> Var:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)


def c_ident(text: str) -> str:
    """an upper-case C identifier made of ``text`` (non-identifier characters as '_')"""
    s = re.sub(r"\W", "_", str(text)).upper()
    return s if s and not s[0].isdigit() else "_" + s


def check_identifier(name) -> str:
    if not isinstance(name, str) or not _IDENT.fullmatch(name):
        raise ParameterError(f"model identifier must be a C identifier (letters, digits, '_', not starting with a "
                             f"digit, at most 63 characters), got {name!r}")
    return name


def platform_folder() -> tuple[str, str]:
    """(binaries/ sub-folder, shared-library suffix) of this machine, as FMI 2.0 names them"""
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    system = platform.system()
    if system == "Windows":
        return f"win{bits}", ".dll"
    if system == "Darwin":
        return f"darwin{bits}", ".dylib"
    return f"linux{bits}", ".so"


def dataclass_vars(obj, prefix: str) -> list:
    """read-only parameters (``calculatedParameter``) of every scalar field of the dataclass ``obj`` (a gain set,
    StageParams, Realism, ...; nested dataclasses flattened as ``prefix.field.sub``, tuples of numbers as
    ``name[1]``, ...), with the unit and the description of the field's docstring"""
    from ...controllers.serialization import field_docs, field_units
    from ...models.params import PARAM_UNITS, StageParams

    out = []
    docs = field_docs(type(obj))
    units = PARAM_UNITS if isinstance(obj, StageParams) else field_units(type(obj))
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        name = prefix + f.name
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            out += dataclass_vars(v, name + ".")
            continue
        doc = docs.get(f.name, "")
        unit = units.get(f.name, "-")
        if unit not in ("-", "samples") and not is_unit(unit):  # e.g. "[y_min, y_max]" before the unit
            unit = next((u for u in re.findall(r"\[([^\[\]]+)\]", doc) if is_unit(u)), "-")
        if isinstance(v, bool):
            out.append(Var(name, "Boolean", "calculatedParameter", "fixed", v, doc))
        elif isinstance(v, int):
            out.append(Var(name, "Integer", "calculatedParameter", "fixed", v, doc))
        elif isinstance(v, float):
            if not math.isfinite(float(v)):
                continue
            out.append(Var(name, "Real", "calculatedParameter", "fixed", float(v), doc,
                           unit if unit not in ("-", "samples") else ""))
        elif isinstance(v, str):
            out.append(Var(name, "String", "calculatedParameter", "fixed", v, doc))
        elif isinstance(v, tuple | list) and all(_number(x) for x in v):
            for i, x in enumerate(v):
                out.append(Var(f"{name}[{i + 1}]", "Real", "calculatedParameter", "fixed", float(x), doc,
                               unit if unit not in ("-", "samples") else ""))
        elif isinstance(v, tuple | list) and all(isinstance(r, tuple | list) and all(map(_number, r)) for r in v):
            # rows of numbers (e.g. input_play: (radius [V], weight [-]) pairs): name[row,column], the units
            # in the description (they differ between the columns)
            for i, row in enumerate(v):
                for j, x in enumerate(row):
                    out.append(Var(f"{name}[{i + 1},{j + 1}]", "Real", "calculatedParameter", "fixed", float(x), doc))
    return out


def _number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


# ------------------------------------------------------------------------------------------------
# units
# ------------------------------------------------------------------------------------------------
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1}, "rad": {"rad": 1},
            "N": {"kg": 1, "m": 1, "s": -2}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "Hz": {"s": -1},
            "W": {"kg": 1, "m": 2, "s": -3}, "J": {"kg": 1, "m": 2, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2}}


def is_unit(text: str) -> bool:
    """``text`` is a unit made of SI symbols (e.g. "V/(m s)", "m/s^2", "N*s/m"), not a bracketed remark"""
    return bool(re.fullmatch(r"[A-Za-z0-9^*/() .-]+", text)) and all(
        tok in _DERIVED for tok in re.findall(r"[A-Za-z]+", text)) and bool(re.search(r"[A-Za-z]", text))


def unit_definition(unit: str) -> dict | None:
    """the SI base-unit exponents of a unit text such as "N*s/m" or "m/s^2" (None when a factor is not a
    known SI unit); "1/s" and "V/V" work"""
    num, _, den = unit.partition("/")
    if "/" in den:
        return None
    exps: dict = {}
    for part, sign in ((num, 1), (den, -1)):
        for tok in part.split("*") if part else []:
            tok = tok.strip()
            m = re.fullmatch(r"([A-Za-z]+)(?:\^(-?\d+))?", tok)
            if tok == "1":
                continue
            if m is None or m.group(1) not in _DERIVED:
                return None
            n = int(m.group(2) or 1) * sign
            for b, e in _DERIVED[m.group(1)].items():
                exps[b] = exps.get(b, 0) + e * n
    return {b: e for b, e in exps.items() if e}


def _unit_xml(unit: str) -> str:
    exps = unit_definition(unit)
    if exps is None:
        return f"    <Unit name={quoteattr(unit)}/>"
    attrs = "".join(f' {b}="{exps[b]}"' for b in _BASE if b in exps)
    return f"    <Unit name={quoteattr(unit)}>\n      <BaseUnit{attrs}/>\n    </Unit>"


# ------------------------------------------------------------------------------------------------
# modelDescription.xml
# ------------------------------------------------------------------------------------------------
def assign(variables) -> tuple:
    """the variables with value references (per FMI type, in order) and unique C names"""
    count = {t: 0 for t in _TYPES}
    out, names = [], set()
    for v in variables:
        if v.type not in _TYPES:
            raise ParameterError(f"FMI variable {v.name!r}: type must be one of {_TYPES}, got {v.type!r}")
        if v.name in names:
            raise ParameterError(f"FMI variable {v.name!r} is declared twice")
        names.add(v.name)
        out.append(replace(v, vr=count[v.type], c_name=f"VR_{c_ident(v.name)}"))
        count[v.type] += 1
    if len({v.c_name for v in out}) != len(out):
        raise ParameterError("FMI variable names must differ in more than punctuation and case")
    return tuple(out)


def _xml_value(v: Var, value) -> str:
    if v.type == "Real":
        value = float(value)
        return "NaN" if math.isnan(value) else ("INF" if value == math.inf else ("-INF" if value == -math.inf
                                                                                 else repr(value)))
    if v.type == "Integer":
        return str(int(value))
    if v.type == "Boolean":
        return "true" if value else "false"
    return str(value)


def model_description(*, model_name: str, identifier: str, guid: str, description: str, variables, dt: float,
                      stop_time: float, sources) -> str:
    units = sorted({v.unit for v in variables if v.unit})
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(model_name)} guid={quoteattr(guid)}',
             f'  description={quoteattr(description)}',
             f'  generationTool="piezostage {__version__}" variableNamingConvention="structured"'
             ' numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier="{identifier}" needsExecutionTool="false"'
             ' canHandleVariableCommunicationStepSize="false" canInterpolateInputs="false"'
             ' maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false"'
             ' canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="true" canSerializeFMUstate="true"'
             ' providesDirectionalDerivative="false">',
             "    <SourceFiles>"]
    lines += [f"      <File name={quoteattr(s)}/>" for s in sources if s.endswith(".c")]
    lines += ["    </SourceFiles>", "  </CoSimulation>"]
    if units:
        lines += ["  <UnitDefinitions>"] + [_unit_xml(u) for u in units] + ["  </UnitDefinitions>"]
    lines += ["  <LogCategories>",
              '    <Category name="logStatusError" description="errors: bad calls, a failed step"/>',
              '    <Category name="logEvents" description="warnings: e.g. a communication point off the FMU\'s time"/>',
              "  </LogCategories>",
              f'  <DefaultExperiment startTime="0.0" stopTime="{stop_time!r}" stepSize="{dt!r}"/>',
              "  <ModelVariables>"]
    for i, v in enumerate(variables, 1):
        attrs = [f"name={quoteattr(v.name)}", f'valueReference="{v.vr}"']
        if v.description:
            attrs.append(f"description={quoteattr(v.description)}")
        attrs += [f'causality="{v.causality}"', f'variability="{v.variability}"']
        inner = []
        if v.unit and v.type == "Real":
            inner.append(f"unit={quoteattr(v.unit)}")
        if v.has_start:
            inner.append(f"start={quoteattr(_xml_value(v, v.value))}")
        lines.append(f"    <!-- {i} --><ScalarVariable {' '.join(attrs)}>")
        lines.append(f"      <{v.type}{''.join(' ' + a for a in inner)}/>")
        lines.append("    </ScalarVariable>")
    lines += ["  </ModelVariables>", "  <ModelStructure>"]
    outputs = [i for i, v in enumerate(variables, 1) if v.causality == "output"]
    initial = [i for i, v in enumerate(variables, 1) if v.causality in ("output", "calculatedParameter")]
    if outputs:
        # an output changes in fmi2DoStep only, never with an input set at the same communication point
        lines += ["    <Outputs>"] + [f'      <Unknown index="{i}" dependencies=""/>' for i in outputs] + ["    </Outputs>"]
    if initial:
        lines += ["    <InitialUnknowns>"] + [f'      <Unknown index="{i}"/>' for i in initial] + ["    </InitialUnknowns>"]
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# model.h / model.c
# ------------------------------------------------------------------------------------------------
_MODEL_H = """/* model.h -- the model behind fmi2_wrapper.c (generated by piezostage ${version}) */
#ifndef PIEZOSTAGE_FMU_MODEL_H
#define PIEZOSTAGE_FMU_MODEL_H

#include <stddef.h>
${includes}
#define MODEL_GUID "${guid}"
#define MODEL_DT ${dt}   /* the fixed communication step [s] */

#define MODEL_N_REAL ${n_real}
#define MODEL_N_INTEGER ${n_integer}
#define MODEL_N_BOOLEAN ${n_boolean}
#define MODEL_N_STRING ${n_string}

/* value references (one numbering per FMI type) */
${vrs}

typedef struct {
    double r[${d_real}];
    int i[${d_integer}];
    int b[${d_boolean}];
    const char *s[${d_string}];
${fields}
} model_data;

/* start values of every variable (as in modelDescription.xml), before initialisation */
void model_defaults(model_data *m);
/* may variable `vr` of FMI type `type` (0 Real, 1 Integer, 2 Boolean, 3 String) be set: 0 never,
 * 1 until initialisation ends (parameters), 2 always (inputs) */
int model_settable(int type, unsigned vr);
/* end of initialisation: the state from the parameters, the outputs at the start time; 0 = ok, else the
 * reason in msg */
int model_init(model_data *m, char *msg, size_t n);
/* one communication step of MODEL_DT: reads the inputs, updates the state and the outputs; 0 = ok */
int model_step(model_data *m, char *msg, size_t n);

#endif
"""

_MODEL_C = """/* model.c -- the ${what} behind fmi2_wrapper.c (generated by piezostage ${version}) */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model.h"

${top}

void model_defaults(model_data *m)
{
${defaults}
}

int model_settable(int type, unsigned vr)
{
${settable}
    (void)vr;
    return 0;
}

int model_init(model_data *m, char *msg, size_t n)
{
    (void)msg;
    (void)n;
${init}
    return 0;
}

int model_step(model_data *m, char *msg, size_t n)
{
    (void)msg;
    (void)n;
${step}
    return 0;
}
"""

_ARRAY = {"Real": "r", "Integer": "i", "Boolean": "b", "String": "s"}


def _c_value(v: Var, value) -> str:
    if v.type == "Real":
        return c_literal(float(value))
    if v.type in ("Integer", "Boolean"):
        return str(int(value))
    return json.dumps(str(value), ensure_ascii=True)


def model_sources(variables, *, guid: str, dt: float, what: str, includes=(), fields: str = "", top: str = "",
                  init: str = "", step: str = "", defaults: str = "") -> tuple[str, str]:
    """the texts of model.h and model.c (``fields``: extra members of ``model_data``; ``top``: C before the
    model functions; ``init`` / ``step`` / ``defaults``: their bodies, with the variables' VR_ macros)"""
    from string import Template

    n = {t: sum(1 for v in variables if v.type == t) for t in _TYPES}
    subs = dict(version=__version__, guid=guid, dt=c_literal(dt),
                includes="".join(f'#include "{h}"\n' for h in includes),
                vrs="\n".join(f"#define {v.c_name} {v.vr}   /* {v.type} {v.name} */" for v in variables),
                fields=fields, **{f"n_{t.lower()}": n[t] for t in _TYPES},
                **{f"d_{t.lower()}": max(1, n[t]) for t in _TYPES})
    header = Template(_MODEL_H).substitute(subs)
    lines = [f"    m->{_ARRAY[v.type]}[{v.c_name}] = {_c_value(v, v.value)};" for v in variables]
    if defaults:
        lines.append(defaults)
    settable = []
    for k, t in enumerate(_TYPES):
        cases = [(v, _SETTABLE[v.causality]) for v in variables if v.type == t and v.causality in _SETTABLE]
        if cases:
            settable.append(f"    if (type == {k}) {{")
            settable += [f"        if (vr == {v.c_name}) return {w};" for v, w in cases]
            settable.append("    }")
    source = Template(_MODEL_C).substitute(version=__version__, what=what, top=top, defaults="\n".join(lines),
                                           settable="\n".join(settable), init=init, step=step)
    return header, source


# ------------------------------------------------------------------------------------------------
# build
# ------------------------------------------------------------------------------------------------
def build_fmu(path, *, identifier: str, model_name: str, description: str, variables, dt: float, what: str,
              kind: str, extra_sources: dict | None = None, includes=(), fields: str = "", top: str = "",
              init: str = "", step: str = "", defaults: str = "", stop_time: float = 1.0,
              cc: str | None = None) -> FMUExport:
    """compile and write the FMU archive ``path`` (atomically); see the module docstring"""
    from ...io import ensure_dir

    identifier = check_identifier(identifier)
    path = Path(path)
    if path.suffix != ".fmu":
        raise ParameterError(f"the FMU file must end in .fmu, got {str(path)!r}")
    compiler = find_compiler(cc)
    if compiler is None:
        raise DeployError(f"no C compiler found (tried {cc!r} and $CC, cc, gcc, clang on PATH): building an FMU "
                          "compiles its C sources; install one (e.g. 'apt-get install gcc') or pass cc=")
    variables = assign(variables)
    extra_sources = dict(extra_sources or {})
    statics = {name: (_C_DIR / name).read_text() for name in STATIC_SOURCES}

    def texts(guid):
        h, c = model_sources(variables, guid=guid, dt=dt, what=what, includes=includes, fields=fields, top=top,
                             init=init, step=step, defaults=defaults)
        src = {**statics, "model.h": h, "model.c": c, **extra_sources}
        xml = model_description(model_name=model_name, identifier=identifier, guid=guid, description=description,
                                variables=variables, dt=dt, stop_time=stop_time, sources=sorted(src))
        return src, xml

    src0, xml0 = texts("")
    digest = hashlib.sha256((xml0 + "".join(f"\0{k}\0{src0[k]}" for k in sorted(src0))).encode()).digest()
    guid = "{" + str(uuid.UUID(bytes=digest[:16], version=5)) + "}"
    src, xml = texts(guid)
    folder, suffix = platform_folder()
    out_dir = ensure_dir(path.parent if str(path.parent) else ".")
    with tempfile.TemporaryDirectory(prefix="piezostage-fmu-") as tmp:
        tmp = Path(tmp)
        sdir = tmp / "sources"
        sdir.mkdir()
        for name, text in src.items():
            (sdir / name).write_text(text)
        lib = tmp / f"{identifier}{suffix}"
        c_files = [str(sdir / n) for n in sorted(src) if n.endswith(".c")]
        _compile(compiler, [*CFLAGS, "-fPIC", "-shared", "-fvisibility=hidden", "-I", str(sdir), *c_files, "-o",
                            str(lib), "-lm"], f"compiling the FMU {identifier!r}")
        fd, part = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=out_dir)
        os.close(fd)
        try:
            with zipfile.ZipFile(part, "w", compression=zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", xml)
                z.write(lib, f"binaries/{folder}/{identifier}{suffix}")
                for name in sorted(src):
                    z.writestr(f"sources/{name}", src[name])
            os.replace(part, path)
        except BaseException:
            Path(part).unlink(missing_ok=True)
            raise
    shutil.rmtree(tmp, ignore_errors=True)
    return FMUExport(path=path, model_identifier=identifier, guid=guid, kind=kind, fs=1.0 / dt,
                     variables=variables, platform=folder)
