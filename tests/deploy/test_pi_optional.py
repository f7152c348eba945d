"""PIPython is optional: with it hidden, the package imports, the virtual controller serves, the
bridge says how to install it, and the deploy tests run (those that need PIPython skip)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from runenv import python_env

TESTS = Path(__file__).resolve().parents[1]
REPO = TESTS.parent

HIDE = """
import sys
class _HidePIPython:
    def find_spec(self, name, path=None, target=None):
        if name == "pipython" or name.startswith("pipython."):
            raise ModuleNotFoundError(f"{name} is hidden for this test", name=name)  # what importorskip skips on
        return None
sys.meta_path.insert(0, _HidePIPython())
for _m in [m for m in sys.modules if m == "pipython" or m.startswith("pipython.")]:
    del sys.modules[_m]
"""


def _run(code: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = python_env()
    return subprocess.run([sys.executable, "-c", HIDE + code], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO, env=env)


def test_without_pipython_the_package_works_and_the_deploy_tests_run():
    code = f"""
import socket
import pytest
import piezostage as ps
import piezostage.cli
from piezostage.deploy import pi
from piezostage.deploy.gcs import GCSServer, VirtualController
from piezostage.errors import PiezostageError
assert ps.deploy.pi is pi and ps.deploy.gcs.VirtualController is VirtualController   # lazy attributes
try:
    import pipython
    raise SystemExit("pipython was importable")
except ImportError:
    pass
with GCSServer(VirtualController(lockstep=True), port=0) as srv:
    s = socket.create_connection(("127.0.0.1", srv.port), timeout=60)
    s.sendall(b"*IDN?\\n")
    assert s.recv(4096).startswith(b"piezostage"), "no identity"
    s.close()
    try:
        pi.PIStage(f"pi://127.0.0.1:{{srv.port}}")
        raise SystemExit("PIStage opened without PIPython")
    except PiezostageError as exc:
        assert "pip install" in str(exc), str(exc)
        print("bridge:", exc)
rc = pytest.main(["-q", "-p", "no:cacheprovider", "-p", "no:randomly", "-rs",
                  {str(TESTS / "deploy" / "gcs" / "test_server.py")!r}, {str(TESTS / "deploy" / "test_pi.py")!r}])
raise SystemExit(int(rc))
"""
    res = _run(code, timeout=900)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "bridge:" in res.stdout and "piezostage[pi]" in res.stdout
    passed = int(re.search(r"(\d+) passed", res.stdout).group(1))
    assert passed >= 7                                    # the server tests ran
    assert re.search(r"SKIPPED \[1\] .*test_pi.py.*pipython", res.stdout)   # the PIPython ones skipped


def test_only_the_pipython_tests_import_it():
    """every other test module runs without PIPython: none of them imports it"""
    users = sorted(p.relative_to(TESTS).as_posix() for p in TESTS.rglob("*.py")
                   if p != Path(__file__).resolve() and re.search(r"^\s*(import pipython|from pipython)|importorskip\(\"pipython\"\)",
                                p.read_text(encoding="utf-8"), re.M))
    assert users == ["deploy/test_cli_gcs.py", "deploy/test_pi.py"]
    for rel in users:
        text = (TESTS / rel).read_text(encoding="utf-8")
        first = text.index('importorskip("pipython")')
        assert first < text.index("from pipython"), f"{rel} imports pipython before importorskip"
