"""The ``>>>`` examples in the package's docstrings are run as tests: an example that no longer holds
fails the suite (doctest, module by module)."""

import doctest
import importlib
import pkgutil

import pytest

import piezostage


def _modules_with_examples():
    found = []
    for info in pkgutil.walk_packages(piezostage.__path__, prefix="piezostage."):
        if info.name.rsplit(".", 1)[-1] in ("__main__",) or "._dispatch_gen" in info.name:
            continue
        spec = importlib.util.find_spec(info.name)
        origin = getattr(spec, "origin", None)
        if origin and origin.endswith(".py"):
            with open(origin, encoding="utf-8") as fh:
                if ">>>" in fh.read():
                    found.append(info.name)
    return found


MODULES = _modules_with_examples()


def test_the_package_has_examples():
    # the scan finds the modules whose docstrings carry examples (guards against a scan finding nothing)
    assert len(MODULES) >= 8, MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    tests = [t for t in finder.find(module, name) if t.examples]
    assert tests, f"{name} mentions '>>>' but has no runnable example"
    out = []
    for t in tests:
        runner.run(t, out=out.append)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, "".join(out)
