"""Command-line interface: a thin layer over the package (one module per command under ``_cli``).

User mistakes (bad options, unreadable files, invalid parameters) end with exit code 2 and a
one-paragraph message, never a traceback.
"""

from __future__ import annotations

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


@app.callback()
def _root(version: bool = typer.Option(False, "--version", help="print the version and exit", is_eager=True)):
    if version:
        from . import __version__

        typer.echo(f"piezostage {__version__}")
        raise typer.Exit(0)


def main(argv=None) -> int:
    """entry point of the ``piezostage`` script (one BLAS thread unless the environment says otherwise:
    :mod:`piezostage._threads`, set before numpy is loaded)"""
    from ._cli.common import run_app
    from ._threads import default_blas_env

    default_blas_env()
    return run_app(app, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
