"""The console script ends its process without tearing down the interpreter's modules
(``piezostage.cli.script``), after doing what that teardown does that matters: the exit status, the
output on both streams, the ``atexit`` functions and threading's exit hooks."""

import subprocess
import sys

# a console script's run, with an atexit function and a threading exit hook registered first
_SCRIPT = """
import atexit, sys, threading
atexit.register(lambda: sys.stdout.write("atexit ran\\n"))
threading._register_atexit(lambda: sys.stdout.write("threading hook ran\\n"))
sys.argv = ["piezostage", *sys.argv[1:]]
from piezostage.cli import script
sys.stdout.write("x" * 100000)   # buffered output, not yet flushed when script() ends the process
script()
sys.stdout.write("never reached\\n")
"""


def _run(*args):
    return subprocess.run([sys.executable, "-c", _SCRIPT, *args], capture_output=True, text=True)


def test_exit_status_output_and_exit_hooks():
    r = _run("--version")
    assert r.returncode == 0
    assert r.stdout.startswith("x" * 100000) and "piezostage " in r.stdout
    assert "atexit ran" in r.stdout and "threading hook ran" in r.stdout
    assert "never reached" not in r.stdout


def test_a_user_mistake_keeps_its_exit_status_and_message():
    r = _run("reproduce", "--jobs", "0")
    assert r.returncode == 2
    assert "--jobs" in r.stderr and "Traceback" not in r.stderr
    assert "atexit ran" in r.stdout


def test_a_closed_pipe_is_not_an_error():
    # the reader goes away before the help is written: click ends with status 1 as it always did, no traceback
    script = "import sys; sys.argv = ['piezostage', '--help']; from piezostage.cli import script; script()"
    code = f"import subprocess, sys; p = subprocess.Popen([sys.executable, '-c', {script!r}], " \
           "stdout=subprocess.PIPE, stderr=subprocess.PIPE); p.stdout.close(); err = p.stderr.read(); " \
           "print(p.wait(), b'Traceback' in err)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    rc, traceback = r.stdout.split()
    assert traceback == "False" and rc == "1"


def test_without_the_private_hooks_the_interpreter_exits_as_usual():
    # another Python without atexit._run_exitfuncs: script() leaves the exit to the interpreter (sys.exit)
    r = subprocess.run([sys.executable, "-c", "import atexit; del atexit._run_exitfuncs" + _SCRIPT, "--version"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "piezostage " in r.stdout and "atexit ran" in r.stdout
    assert "never reached" not in r.stdout and "Traceback" not in r.stderr
