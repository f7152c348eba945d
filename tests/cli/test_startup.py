"""Quick start (issue 16 item 3): the CLI's help and its cheap error exits, and ``import piezostage``,
load none of the heavy libraries; they load when a name that needs them is touched."""

import json
import subprocess
import sys

import pytest

HEAVY = ("numba", "scipy", "matplotlib", "dask", "control", "pydantic")

# runs the CLI in a fresh interpreter and prints (exit code, the heavy modules loaded)
_PROBE = """
import json, sys
from piezostage.cli import main
rc = main(sys.argv[1:])
heavy = sorted({m.split('.')[0] for m in sys.modules} & set(%r))
print(json.dumps([rc, heavy]))
""" % (HEAVY,)


def _cli(*args):
    r = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, check=True)
    rc, heavy = json.loads(r.stdout.strip().splitlines()[-1])
    return rc, heavy, r.stdout + r.stderr


def test_help_imports_no_heavy_library():
    rc, heavy, out = _cli("--help")
    assert rc == 0 and "reproduce" in out and "simulate" in out
    assert heavy == []


@pytest.mark.parametrize("command", ["reproduce", "simulate", "identify", "monte-carlo"])
def test_command_help_imports_no_heavy_library(command):
    rc, heavy, out = _cli(command, "--help")
    assert rc == 0 and f"piezostage {command}" in out
    assert heavy == []


def test_design_help_lists_the_registered_families():
    rc, _, out = _cli("design", "--help")
    from piezostage.controllers import registry

    assert rc == 0 and all(name in out for name in registry.names())


@pytest.mark.parametrize("args, says", [
    (("reproduce", "--jobs", "0"), "--jobs"),
    (("reproduce", "--config", "no/such/suite.toml"), "does not exist"),
])
def test_cheap_error_exits_import_no_kernels(args, says):
    rc, heavy, out = _cli(*args)
    assert rc == 2 and says in out and "Traceback" not in out
    assert not {"numba", "scipy", "matplotlib"} & set(heavy)


def test_import_is_lazy_and_names_load_on_first_use():
    code = ("import sys, piezostage as ps; h = %r; "
            "before = [m for m in h if m in sys.modules]; "
            "f = ps.simulate; after = [m for m in h if m in sys.modules]; "
            "print(before, 'numba' in after, callable(f), set(ps.__all__) <= set(dir(ps)))" % (HEAVY,))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["[]", "True", "True", "True"]


def test_version_prints_and_exits_without_a_command():
    rc, heavy, out = _cli("--version")
    from piezostage import __version__

    assert rc == 0 and f"piezostage {__version__}" in out and "Missing command" not in out
    assert heavy == []


def test_a_missing_record_is_told_before_the_identification_loads(tmp_path):
    rc, heavy, out = _cli("identify", str(tmp_path / "no-such.csv"), "--family", "hfm", "--input", "u",
                          "--output", "y", "--out", str(tmp_path / "m.json"))
    assert rc == 2 and "does not exist" in out and "no-such.csv" in out and "Traceback" not in out
    assert not {"numba", "scipy", "matplotlib"} & set(heavy)
