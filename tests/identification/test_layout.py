"""The identification package's layout (issue 11 item 3): no import cycle, counting imports inside
functions too, and no family module importing another family module."""

import ast
from pathlib import Path

import piezostage.identification as ident

ROOT = Path(ident.__file__).parent
FAMILY_MODULES = {"hfm", "bouc_wen", "linear", "prandtl_ishlinskii"}


def _graph() -> dict[str, set[str]]:
    """module -> modules of piezostage it imports (anywhere in the file), as dotted names"""
    pkg = "piezostage.identification"
    g = {}
    for f in ROOT.glob("*.py"):
        mod = pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"
        base = pkg.split(".")
        deps = set()
        for n in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(n, ast.ImportFrom):
                if n.level:
                    parts = base[: len(base) - (n.level - 1)] + (n.module.split(".") if n.module else [])
                    target = ".".join(parts)
                    if n.module is None:  # from . import x
                        deps.update(f"{target}.{a.name}" for a in n.names)
                    else:
                        deps.add(target)
                elif n.module and n.module.startswith("piezostage"):
                    deps.add(n.module)
            elif isinstance(n, ast.Import):
                deps.update(a.name for a in n.names if a.name.startswith("piezostage"))
        g[mod] = deps
    return g


def test_no_import_cycle_inside_identification():
    g = _graph()
    pkg = "piezostage.identification"

    def reach(a):
        seen, todo = set(), [a]
        while todo:
            for b in g.get(todo.pop(), ()):
                if b in g and b not in seen:
                    seen.add(b)
                    todo.append(b)
        return seen

    for m in g:
        if m != pkg:  # the package __init__ imports its modules; a module importing it back is a cycle
            assert m not in reach(m), f"{m} imports itself through a cycle"
            assert pkg not in g[m], f"{m} imports the package __init__ (which imports {m})"
    # nothing in identification imports the package root (which imports identification)
    for m, deps in g.items():
        assert "piezostage" not in deps, f"{m} imports the package root"


def test_no_family_imports_another_family():
    g = _graph()
    for fam in FAMILY_MODULES:
        mod = f"piezostage.identification.{fam}"
        others = {f"piezostage.identification.{o}" for o in FAMILY_MODULES - {fam}}
        assert not (g[mod] & others), f"{fam} imports {sorted(g[mod] & others)}"


def test_the_interface_module_imports_no_family():
    g = _graph()
    for m in ("base", "model", "analysis", "problem", "optimise", "delay", "upsample", "_simulate", "_registry"):
        deps = g[f"piezostage.identification.{m}"]
        fams = {d for d in deps if d.rsplit(".", 1)[-1] in FAMILY_MODULES}
        assert not fams, f"{m} imports the families {sorted(fams)}"
