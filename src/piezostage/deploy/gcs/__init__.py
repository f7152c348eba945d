"""A virtual PI GCS controller backed by the digital twin, served over TCP (``piezostage serve-gcs``).

PIPython (PI's own client library) connects to it unchanged, ``GCSDevice(gateway=PISocket(host,
port))``, and finds three axes ``1``, ``2``, ``3`` (the twin's X, Y, Z with their coupling, positions
in um, voltages in V) under a servo of piezostage's (its PID by default, or a designed controller),
with the wave generator and data recorder of PI's digital piezo controllers. See
``docs/gcs.md`` for the command subset, the units and the timing.

* :class:`VirtualController` -- the controller state and the twin, advancing in servo cycles (real
  time, or lockstep: time passes only while a client waits on it);
* :data:`COMMANDS` -- the command table (one record per command; ``HLP?`` is built from it);
* :class:`GCSServer` -- the TCP server (robust to malformed, oversized and concurrent clients).
"""

from .commands import COMMANDS, IDENTITY, PARAMETERS
from .errors import CODES, GCSFault
from .machine import AXES, RECORD_OPTIONS, TRIGGER_SOURCES, VirtualController
from .server import MAX_LINE, GCSServer, LineSplitter, Session

__all__ = ["VirtualController", "GCSServer", "Session", "LineSplitter", "COMMANDS", "PARAMETERS", "CODES",
           "GCSFault", "AXES", "RECORD_OPTIONS", "TRIGGER_SOURCES", "IDENTITY", "MAX_LINE"]
