"""The environment of a subprocess that must run the same piezostage as the test process.

Whether the package is installed (``pip install .``, a copy in site-packages), installed editable,
or taken from ``src/`` through PYTHONPATH, the subprocess imports the very files this process
imported, and so shares their compiled-kernel cache (a subprocess importing another copy would
compile every kernel again: minutes on a loaded machine).
"""

from __future__ import annotations

import os
from pathlib import Path

import piezostage

#: the folder that holds the imported ``piezostage`` package (``src/`` or ``site-packages/``)
PACKAGE_ROOT = Path(piezostage.__file__).resolve().parents[1]


def python_env(base: dict | None = None, **extra: str) -> dict:
    """``base`` (default ``os.environ``) with PYTHONPATH led by the imported package's folder, plus ``extra``"""
    env = dict(os.environ if base is None else base)
    rest = env.get("PYTHONPATH", "")
    env["PYTHONPATH"] = os.pathsep.join([str(PACKAGE_ROOT)] + ([rest] if rest else []))
    env.update(extra)
    return env


def default_sigint() -> None:
    """``preexec_fn`` of a subprocess a test interrupts with SIGINT: the default disposition, so that
    Python installs its KeyboardInterrupt handler even when the test run itself was started with SIGINT
    ignored (a shell's background job without job control passes that on to every descendant)"""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def hold_folder(folder):
    """a subprocess that holds ``folder`` (:func:`piezostage.io.folder_lock`) until its stdin closes;
    returned once it holds it (close ``proc.stdin`` and wait to let go)"""
    import subprocess
    import sys

    code = ("import sys\nfrom piezostage import io\n"
            f"with io.folder_lock({str(folder)!r}):\n    print('held', flush=True)\n    sys.stdin.read()\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env=python_env())
    line = proc.stdout.readline().strip()
    if line != "held":
        proc.kill()
        raise AssertionError(f"the holder of {folder} did not start (printed {line!r})")
    return proc
