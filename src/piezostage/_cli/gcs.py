"""``piezostage serve-gcs``: a virtual PI GCS controller on TCP, its axes the digital twin under a servo."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import typer

from .common import choice, fail, renamed

__all__ = ["register"]


def serve_gcs_cmd(
    port: int = typer.Option(50000, "--port", help="TCP port (0: a free one, printed)"),
    host: str = typer.Option("127.0.0.1", "--host", help="address to listen on (default loopback; 0.0.0.0 opens it "
                             "to the network)"),
    family: str = typer.Option(None, "--family", help="servo of each axis designed for the twin: pid (piezostage's "
                               "PID + feedforward, the default)"),
    controller: Path = typer.Option(None, "--controller", help="servo of each axis: a CONTROLLER.json written by "
                                    "'piezostage design' (instead of --family)"),
    old_servo: str = typer.Option(None, "--servo", hidden=True),  # the old name: pid or a file under one option
    fs: float = typer.Option(None, "--fs", help="servo rate [Hz] of --family pid (default 20000)"),
    lockstep: bool = typer.Option(False, "--lockstep", help="time passes only while a client waits (ONT?, #9, "
                                  "DRL?, DRR?), as fast as the CPU allows: reproducible runs for tests"),
    seed: int = typer.Option(0, "--seed", help="sensor-noise seed of the twin"),
    ideal: bool = typer.Option(False, "--ideal", help="the bare model (no noise, quantisation, lags, coupling, ...)"),
    max_clients: int = typer.Option(8, "--max-clients", help="connections served at once"),
    verbose: bool = typer.Option(False, "--verbose", help="log every refused command"),
):
    """Serve a virtual PI GCS controller: axes 1, 2, 3 are the twin's X, Y, Z (um, V), with wave
    generator and data recorder; PIPython connects with GCSDevice(gateway=PISocket(host, port))."""
    from ..deploy.gcs import GCSServer, VirtualController
    from ..deploy.gcs.machine import SERVO_FAMILIES
    from ..deploy.gcs.server import configure_logging
    from ..models.twin import digital_twin

    if not 0 <= port <= 65535:
        raise fail(f"--port must be within 0..65535, got {port}")
    if fs is not None and not (math.isfinite(fs) and 1e3 <= fs <= 1e5):
        raise fail(f"--fs must be within [1000, 100000] Hz, got {fs!r}")
    if seed < 0:
        raise fail(f"--seed must be >= 0, got {seed}")
    if not 1 <= max_clients <= 64:
        raise fail(f"--max-clients must be within 1..64, got {max_clients}")
    if old_servo is not None:   # --servo pid is now --family pid, --servo C.json --controller C.json
        if old_servo in SERVO_FAMILIES:
            family = renamed("--servo", "--family", old_servo, family)
        else:
            controller = renamed("--servo", "--controller", Path(old_servo), controller)
    if family is not None and controller is not None:
        raise fail("--family and --controller both choose the servo: give one")
    if controller is not None:
        if not controller.is_file():
            raise fail(f"--controller: no such CONTROLLER.json file {str(controller)!r}")
        if fs is not None:
            raise fail("--fs applies to --family; a designed --controller runs at its own rate")
        servo = controller
    else:
        servo = choice("--family", SERVO_FAMILIES[0] if family is None else family, SERVO_FAMILIES)
    vc = VirtualController(digital_twin(ideal=ideal), servo=servo, fs=fs, seed=seed, lockstep=lockstep)
    server = GCSServer(vc, host=host, port=port, max_clients=max_clients)
    try:
        server.start()
    except OSError as exc:
        raise fail(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    handler = configure_logging(verbose)
    typer.echo(f"{vc.describe()}", err=True)
    typer.echo(f"listening on {host}:{server.port} (Ctrl-C stops)", err=True)
    typer.echo(f"port {server.port}")  # stdout: the port, for scripts that asked for a free one
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.stop()
    finally:
        logging.getLogger("piezostage.gcs").removeHandler(handler)   # the log ends with the server
    typer.echo(f"stopped at t = {vc.t:.6g} s after {server.clients_served} client(s)"
               + (f"; {vc.failures} twin failure(s), last: {vc.last_failure}" if vc.failures else ""), err=True)


def register(app: typer.Typer) -> None:
    app.command("serve-gcs")(serve_gcs_cmd)
