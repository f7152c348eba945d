"""Test configuration: floating-point errors raise; tests run from the repository root."""

import os
from pathlib import Path

import numpy as np
import pytest

# every floating-point error raises (STYLE.md); underflow to zero is not an error and is ignored
np.seterr(all="raise", under="ignore")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """path of ../shared/data (tests that need it skip when it is absent)"""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not available")
    return SHARED_DATA


def in_ci() -> bool:
    """True on the CI machine (CI=true), where nothing may be skipped for a missing tool"""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def c_compiler() -> str:
    """path of the system C compiler; a test that needs one skips without it, except in CI (CI=true), where
    a missing compiler is a failure (.ci/run installs gcc): the C export's bit-identity must be checked"""
    from piezostage.deploy import find_compiler

    cc = find_compiler()
    if cc is None:
        if in_ci():
            pytest.fail("CI=true but no C compiler (cc, gcc, clang) on PATH: .ci/run should have installed gcc; the "
                        "C export's bit-identity tests must not be skipped in CI")
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: cannot verify the C export")
    return cc


@pytest.fixture(scope="session")
def cmake() -> str:
    """path of cmake (FMPy's build of an FMU from its sources uses it; the test extra installs it): skips
    without it, except in CI (CI=true), where it fails"""
    import shutil

    path = shutil.which("cmake")
    if path is None:
        if in_ci():
            pytest.fail("CI=true but no cmake on PATH: pip install '.[test]' installs it")
        pytest.skip("no cmake on PATH: cannot rebuild an FMU from its sources with FMPy")
    return path


@pytest.fixture(scope="session")
def twin():
    """the built-in digital twin (frozen: safe to share across tests)"""
    import piezostage as ps

    return ps.digital_twin()


@pytest.fixture(autouse=True)
def _np_errors():
    with np.errstate(all="raise", under="ignore"):
        yield


@pytest.fixture(scope="session")
def quick_study(tmp_path_factory):
    """one `piezostage reproduce --quick` run, shared by every test that reads its outputs"""
    import contextlib
    import io
    import json

    from piezostage.cli import main

    out = tmp_path_factory.mktemp("quick") / "results"
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(["reproduce", "--quick", "--out", str(out)])
    assert rc == 0, err.getvalue()
    metrics = json.loads((out / "metrics.json").read_text())
    run = json.loads((out / "run.json").read_text())
    return {"out": out, "stdout": buf.getvalue(), "metrics": metrics, "run": run}
