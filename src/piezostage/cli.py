"""Command-line interface: a thin layer over the package (one module per command under ``_cli``).

User mistakes (bad options, unreadable files, invalid parameters) end with exit code 2 and a
one-paragraph message, never a traceback.
"""

from __future__ import annotations

import os
import sys

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="piezostage: identify, control and simulate piezo-driven nanopositioning stages.")

# -- command registration: one line per command module -----------------------------------------
from ._cli import analyze as _analyze  # noqa: E402
from ._cli import design as _design  # noqa: E402
from ._cli import export as _export  # noqa: E402
from ._cli import gcs as _gcs  # noqa: E402
from ._cli import fmu as _fmu  # noqa: E402
from ._cli import frf as _frf  # noqa: E402
from ._cli import identify as _identify  # noqa: E402
from ._cli import learn as _learn  # noqa: E402
from ._cli import montecarlo as _montecarlo  # noqa: E402
from ._cli import reproduce as _reproduce  # noqa: E402
from ._cli import simulate as _simulate  # noqa: E402
from ._cli import sweep as _sweep  # noqa: E402

_reproduce.register(app)
_simulate.register(app)
_identify.register(app)
_design.register(app)
_montecarlo.register(app)
_sweep.register(app)
_export.register(app)
_fmu.register(app)
_gcs.register(app)
_frf.register(app)
_analyze.register(app)
_learn.register(app)
# -----------------------------------------------------------------------------------------------


def _print_version(version: bool) -> None:
    """``--version``: print it and exit, as soon as the option is read (with or without a command)"""
    if version:
        from . import __version__

        typer.echo(f"piezostage {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(version: bool = typer.Option(False, "--version", help="print the version and exit", is_eager=True,
                                       callback=_print_version)):
    pass


def main(argv=None) -> int:
    """entry point of the ``piezostage`` script (one BLAS thread unless the environment says otherwise:
    :mod:`piezostage._threads`, set before numpy is loaded)"""
    from ._cli.common import run_app
    from ._threads import default_blas_env

    default_blas_env()
    return run_app(app, argv)


def script() -> None:
    """the ``piezostage`` console script: :func:`main`, then the process ends as soon as what it holds is
    released, without tearing down its modules. Python's own finalisation frees every object of every
    imported module one by one, which after a study (python-control, scipy.signal, matplotlib, numba: about
    2000 modules) takes 0.3-1 s of a run that has finished. What finalisation does that matters is done
    first, in its order: the non-daemon threads are joined and threading's exit hooks run
    (``concurrent.futures``), then the ``atexit`` functions (multiprocessing, logging, coverage), then the
    standard streams are flushed. Every file the package writes is closed by then (written atomically
    within a ``with``). Any failure in that sequence falls back on the interpreter's full exit."""
    _exit_now(main())


def _exit_now(rc: int) -> None:
    """end the process with exit status ``rc`` after the steps of :func:`script`"""
    import atexit
    import threading

    shutdown = getattr(threading, "_shutdown", None)  # what Py_Finalize calls first
    run_hooks = getattr(atexit, "_run_exitfuncs", None)
    if shutdown is None or run_hooks is None or threading.current_thread() is not threading.main_thread():
        sys.exit(rc)  # another Python, or not the main thread: the interpreter's own exit
    try:
        shutdown()
        run_hooks()
    except BaseException:  # an exit hook failed or was interrupted: the interpreter's own exit reports it
        sys.exit(rc)
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):  # a closed pipe (``piezostage ... | head``) or a closed stream
            pass
    os._exit(rc)


if __name__ == "__main__":  # pragma: no cover
    script()
