"""Shared CLI plumbing: error reporting (exit 2, one line), progress bars, unit helpers.

Nothing here depends on the terminal: an error is one unwrapped line on stderr (whatever COLUMNS,
the path lengths or whether stderr is a terminal), numbers in it read plainly, and rich output on
stderr soft-wraps (a long line stays one line for a script that reads it)."""

from __future__ import annotations

import sys
from contextlib import ExitStack, contextmanager
from enum import Enum

import typer
import typer.core
import typer.main

from ..errors import PiezostageError, plain_text

__all__ = ["run_app", "fail", "progress", "console", "Axis", "late_help", "deprecated", "choice", "renamed",
           "old_command", "hold_out"]


# typer >= 0.29 vendors its own click; accept both families of exceptions (click's only when something
# imported click: importing it for the tuples alone would cost every start about 20 ms)
_CLICK = sys.modules.get("click")
_EXIT = tuple({typer.Exit} | ({_CLICK.exceptions.Exit} if _CLICK else set()))
_ABORT = tuple({typer.Abort} | ({_CLICK.exceptions.Abort} if _CLICK else set()))
_USAGE = tuple(c for c in {getattr(typer, "TyperException", None), getattr(_CLICK, "ClickException", None)}
               if c is not None)


class Axis(str, Enum):
    """a stage axis, as a command-line choice"""

    x = "x"
    y = "y"
    z = "z"


class UserError(Exception):
    """raised by command code for a user's mistake that is not a PiezostageError"""


def console(*, stderr: bool = True):
    """a rich console on stderr (or stdout) that never hard-wraps text: a line longer than the
    terminal soft-wraps on a terminal and stays one line in a file or pipe"""
    from rich.console import Console

    return Console(stderr=stderr, soft_wrap=True)


def one_line(message) -> str:
    """``message`` as one line: white space (newlines included) collapsed, NumPy reprs as numbers"""
    return " ".join(plain_text(str(message)).split())


def _echo_error(message: str) -> None:
    """one unwrapped line on stderr: a script can grep it whatever the terminal width or path length"""
    sys.stderr.write("error: " + one_line(message) + "\n")
    sys.stderr.flush()


def _usage_message(exc) -> str:
    """a click usage error as one line: the problem, then where the help is"""
    # (typer's enum choices say "Value error, 'w' is not one of ..."; the prefix tells a user nothing)
    msg = exc.format_message().replace("Value error, ", "")
    ctx = getattr(exc, "ctx", None)
    if ctx is not None and getattr(ctx, "command_path", None):
        msg += f" (see '{ctx.command_path} --help')"
    return msg


def fail(message: str) -> "typer.Exit":
    """print a one-paragraph error and return an Exit(2) to raise"""
    _echo_error(message)
    return typer.Exit(2)


def deprecated(old: str, new: str) -> None:
    """one line on stderr for an old spelling that still works: ``deprecated: OLD is now NEW ...``"""
    sys.stderr.write(f"deprecated: {old} is now {new} (the old spelling still works for now and will be removed)\n")
    sys.stderr.flush()


def choice(option: str, value: str, choices, aliases: dict | None = None) -> str:
    """``value`` of the option ``option`` checked against ``choices``; an old spelling in ``aliases``
    (old -> new) gives its new name with a deprecation note; anything else exits 2 naming the choices"""
    if aliases and value in aliases:
        deprecated(f"{option} {value}", f"{option} {aliases[value]}")
        return aliases[value]
    if value not in choices:
        raise fail(f"{option} must be one of {', '.join(choices)}; got {value!r}")
    return value


def renamed(old: str, new: str, old_value, value):
    """the value of the option ``new`` given under its old name ``old`` (a hidden option): that value
    with a deprecation note, or ``value`` when ``old`` was not given; both given exits 2"""
    if old_value is None or old_value is False:
        return value
    if value is not None and value is not False:
        raise fail(f"{old} is the old name of {new}: give {new} only")
    deprecated(old, new)
    return old_value


def old_command(app, old: str, new: str, fn) -> None:
    """register ``fn`` (the command ``new``) under its old name ``old`` too: hidden from --help, and it
    prints a deprecation note before running"""
    import functools

    @functools.wraps(fn)
    def run(*args, **kwargs):
        deprecated(f"'piezostage {old}'", f"'piezostage {new}'")
        return fn(*args, **kwargs)

    app.command(old, hidden=True)(run)


def late_help(**helps):
    """a command class whose options' help texts are computed only when the help is shown
    (``piezostage CMD --help``), e.g. the registered controller families, which takes importing the
    kernels: ``app.command("design", cls=late_help(controller=fn))``, ``fn()`` -> the --controller help"""

    class LateHelpCommand(typer.core.TyperCommand):
        def format_help(self, ctx, formatter):
            for param in self.params:
                if param.name in helps:
                    param.help = helps[param.name]()
            return super().format_help(ctx, formatter)

    return LateHelpCommand


_COMMANDS: dict = {}
#: the resources of the commands running in this process (innermost last), released when each ends
_RUNS: list[ExitStack] = []


def hold_out(out, *, what: str = "output folder"):
    """the output folder ``out`` (created if needed), held by this run until the command ends
    (:func:`piezostage.io.folder_lock`): a second run on the same folder meanwhile refuses with one
    line (exit 2) instead of mixing its files with this one's. Call it once the arguments are checked
    (a refused argument leaves no folder behind)."""
    from .. import io as pio

    if not _RUNS:
        raise RuntimeError("hold_out is for a command run by run_app")
    return _RUNS[-1].enter_context(pio.folder_lock(out, what=what))


def _command(app):
    """the click command of the typer app, built once per process (typer rebuilds it from the
    function signatures on every call, a fixed cost of several ms per invocation)"""
    cmd = _COMMANDS.get(id(app))
    if cmd is None:
        cmd = _COMMANDS[id(app)] = typer.main.get_command(app)
        _plain_flags(cmd)
    return cmd


def _plain_flags(cmd) -> None:
    """boolean flags (--help, --quiet, ...) keep their value as it is: typer would otherwise build a
    pydantic validator for a flag left unset, so that ``piezostage CMD --help`` imported pydantic
    (about 0.15 s) for the group's own --help. The values are already True, False or None, which that
    validator returns unchanged. A typer without these internals keeps its own path."""
    try:
        from typer._coercion import PassThroughRuntimeParam
    except ImportError:  # pragma: no cover - another typer
        return
    for sub in [cmd, *getattr(cmd, "commands", {}).values()]:
        help_option = sub.get_help_option(sub.context_class(sub, **sub.context_settings))  # built once, cached
        for param in [*sub.params, *([help_option] if help_option is not None else [])]:
            desc = getattr(param, "type_descriptor", None)
            if getattr(desc, "validation_annotation", None) is bool and getattr(param, "_runtime_param", 0) is None:
                param._runtime_param = PassThroughRuntimeParam(parameter_info=desc.parameter_info, annotation=bool)


def run_app(app, argv=None) -> int:
    """run the typer app; user mistakes -> exit 2 with one message, no traceback"""
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        with ExitStack() as held:   # what the command holds (hold_out) goes when it ends, however it ends
            _RUNS.append(held)
            try:
                rc = _command(app)(args=args, prog_name="piezostage", standalone_mode=False)
            finally:
                _RUNS.pop()
    except _EXIT as exc:
        return int(exc.exit_code or 0)
    except _ABORT:
        typer.echo("aborted", err=True)
        return 130
    except _USAGE as exc:  # usage errors: unknown option, bad choice, missing argument: one line too
        _echo_error(_usage_message(exc))
        return 2
    except (PiezostageError, UserError, FileNotFoundError, PermissionError, IsADirectoryError) as exc:
        msg = str(exc)
        if isinstance(exc, OSError) and exc.filename:
            msg = f"{exc.strerror}: {exc.filename}"
        _echo_error(msg)
        return 2
    except KeyboardInterrupt:
        rc = 130
    if rc == 130:  # Ctrl-C (typer turns a KeyboardInterrupt into exit code 130 without a word)
        sys.stderr.write("interrupted: the files already written are complete; run the command again to redo it\n")
        return 130
    return int(rc) if isinstance(rc, int) else 0


@contextmanager
def progress(description: str, total: float, *, enabled: bool = True):
    """a rich progress bar on stderr; yields ``advance(amount)``"""
    if not enabled:
        yield lambda amount=1: None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console(), transient=False) as prog:
        task = prog.add_task(description, total=total)
        yield lambda amount=1: prog.update(task, advance=amount)
