"""``piezostage reproduce``: the paper's study end to end (identification, design, tracking, report)."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import console, fail

__all__ = ["register"]


class _RichProgress:
    """rich progress bar for the runner (``start(total)`` / ``advance(description)``)"""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self._prog = None
        self._task = None

    def __enter__(self):
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._prog = Progress(TextColumn("[bold]reproduce[/]"), BarColumn(), MofNCompleteColumn(),
                                  TimeElapsedColumn(), TextColumn("{task.description}"), console=console(),
                                  transient=False)
            self._prog.__enter__()
        return self

    def __exit__(self, *exc):
        if self._prog is not None:
            self._prog.__exit__(*exc)
        return False

    def start(self, total: int) -> None:
        if self._prog is not None:
            self._task = self._prog.add_task("identification", total=total)

    def advance(self, description: str) -> None:
        if self._prog is not None and self._task is not None:
            self._prog.update(self._task, advance=1, description=description)

    def note(self, description: str) -> None:
        if self._prog is not None and self._task is not None:
            self._prog.update(self._task, description=description)


def _print_table(records, out: Path, timings: dict, quick: bool, compare: dict | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    from ..reports.report import comparison_table, headline

    header, rows = comparison_table(records, short=True,
                                    ablation=((compare or {}).get("aismc_variant") or {}).get("records"))
    table = Table(title="tracking error RMS / max, per mille of the reference range (true displacement)",
                  title_justify="left")
    for i, h in enumerate(header):
        table.add_column(h, justify="left" if i < 2 else "right")
    for row in rows:
        table.add_row(*[str(c) for c in row])
    con = Console(width=max(100, Console().width), soft_wrap=True)   # the table at >= 100 columns, text unwrapped
    con.print(table)
    h = headline(records)
    if h is not None:
        con.print(f"multi (axis x): AISMC {h['aismc_rms']:.3g} / {h['aismc_max']:.3g} per mille "
                  f"({h['aismc_rms_nm']:.3g} / {h['aismc_max_nm']:.3g} nm); best baseline {h['best_baseline']} "
                  f"{h['baseline_rms']:.3g} / {h['baseline_max']:.3g} per mille: {h['ratio']:.3g}x larger RMS error")
    con.print(f"{'quick study' if quick else 'study'} done in {timings.get('total_s', 0.0):.1f} s; "
              f"wrote {out / 'report.html'}, report.md, metrics.json, run.json and the figures in {out}")


def reproduce_cmd(
    quick: bool = typer.Option(False, "--quick", help="fewer frequencies and shorter runs (multi unchanged); < 1 min"),
    config: Path = typer.Option(None, "--config", help="experiment suite TOML (default: the suite shipped with piezostage)"),
    out: Path = typer.Option(Path("results"), "--out", help="output folder (created if needed; files replaced atomically)"),
    jobs: int = typer.Option(1, "--jobs", help="experiments run in parallel processes (results identical to --jobs 1)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress display and no table"),
):
    """Run the paper's study on the digital twin: identify, design AISMC and the baselines from the
    identified model, run the tracking experiments, and write report.html, report.md, metrics.json,
    run.json and SVG figures to --out."""
    if not 1 <= jobs <= 64:
        raise fail(f"--jobs must be an integer within [1, 64], got {jobs}")
    if config is not None and not config.is_file():
        raise fail(f"--config {str(config)!r} is not a file" if config.exists()
                   else f"--config file {str(config)!r} does not exist")
    from ..experiments.config import load_config  # after the cheap checks: these import the kernels
    from ..experiments.runner import preflight, run_study

    cfg = load_config(config)
    if quick:
        cfg = cfg.for_quick()
    folder = preflight(cfg, out)  # every user mistake surfaces here, before the long work
    with _RichProgress(enabled=not quiet) as prog:
        result = run_study(cfg, folder, jobs=jobs, progress=prog)
    if not quiet:
        _print_table(result.records, folder, result.timings, quick, result.compare)


def register(app: typer.Typer) -> None:
    app.command("reproduce")(reproduce_cmd)
