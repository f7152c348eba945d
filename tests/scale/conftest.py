"""Shared fixtures of the scale tests: a controller at 10 kHz and short runs."""

import pytest

import piezostage as ps

FS = 10_000.0
DURATION = 0.06


@pytest.fixture(scope="session")
def aismc(twin):
    return ps.AISMC(ps.design_aismc(twin, fs=FS, auto=False))


@pytest.fixture(scope="session")
def reference():
    return ps.multi_reference()


@pytest.fixture(scope="session")
def make_cli_app():
    """``make_cli_app(register)``: a typer app with one command module registered"""
    return _cli_app


def _cli_app(register):
    """a typer app with one command module registered (kept a sub-command, as in the real app)"""
    import typer

    a = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    register(a)

    @a.callback()
    def _root():
        pass

    return a
