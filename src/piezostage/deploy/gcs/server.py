"""TCP server of the virtual GCS controller (PI's port 50000 protocol, as PIPython's ``PISocket`` speaks it).

Framing: a command is a line ending with a line feed (a carriage return before it is ignored), or
one of the single-character commands (``#5`` = byte 5, ``#7``, ``#8``, ``#9``, ``#24``, ``#3``) at
the start of a line. Text is read as Latin-1, so any byte sequence is some text.

Robustness: each client is served by its own thread with its own error register; a line longer
than ``max_line`` bytes is discarded up to its line feed and sets error 3; a failing query answers
an empty line (a real controller may stay silent, which costs the client a time-out) and sets its
error; an exception inside a command becomes error 555 and a line in the log, never a dead server;
a client that does not read its answers for ``send_timeout`` seconds, or disconnects, is dropped;
beyond ``max_clients`` connections a new client is closed at once.
"""

from __future__ import annotations

import logging
import socket
import sys
import threading
import traceback

from .commands import COMMANDS, CONTROL_CHARACTERS
from .errors import CODES, GCSFault
from .machine import VirtualController

__all__ = ["GCSServer", "LineSplitter", "Session"]

log = logging.getLogger("piezostage.gcs")

MAX_LINE = 256 * 1024
"""longest command line accepted [bytes] (a wave table goes up in several WAV lines)"""


class LineSplitter:
    """bytes in -> commands out: ``("line", text)``, ``("char", "#5")`` or ``("too_long", n_bytes)``"""

    def __init__(self, max_line: int = MAX_LINE):
        self.max_line = max_line
        self._buf = bytearray()
        self._discarding = 0  # bytes of an over-long line dropped so far (0: not discarding)

    def feed(self, data: bytes) -> list[tuple[str, object]]:
        out: list[tuple[str, object]] = []
        pos, n = 0, len(data)
        while pos < n:
            if self._discarding:
                j = data.find(b"\n", pos)
                if j < 0:
                    self._discarding += n - pos
                    return out
                out.append(("too_long", self._discarding + j - pos))
                self._discarding = 0
                pos = j + 1
                continue
            if not self._buf and data[pos] in CONTROL_CHARACTERS:
                out.append(("char", CONTROL_CHARACTERS[data[pos]]))
                pos += 1
                continue
            j = data.find(b"\n", pos)
            end = n if j < 0 else j
            if len(self._buf) + end - pos > self.max_line:
                self._discarding = len(self._buf) + end - pos
                self._buf.clear()
                if j < 0:
                    return out
                out.append(("too_long", self._discarding))
                self._discarding = 0
                pos = j + 1
                continue
            self._buf += data[pos:end]
            if j < 0:
                return out
            out.append(("line", self._buf.decode("latin-1").rstrip("\r")))
            self._buf.clear()
            pos = j + 1
        return out

    @property
    def pending(self) -> int:
        """bytes of an unfinished line held"""
        return len(self._buf)


class Session:
    """one client's view of the controller: its own error register, shared controller state"""

    def __init__(self, machine: VirtualController):
        self.m = machine
        self.error = 0
        self._failures = machine.failures

    def fail(self, name: str) -> None:
        self.error = CODES[name][0]

    def handle(self, kind: str, item):
        """execute one framed command; returns None, text, or an iterator of byte chunks"""
        m = self.m
        if kind == "too_long":
            self.fail("PI_CNTR_COMMAND_TOO_LONG")
            return None
        text = item if kind == "char" else item.strip()
        if not text:
            return None
        parts = text.split()
        name = parts[0].upper() if kind == "line" else text
        args = parts[1:] if kind == "line" else []
        if m.failures != self._failures:
            self._failures = m.failures
            self.fail("PI_CNTR_UNKNOWN_ERROR")
        if name == "ERR?":
            err, self.error = self.error, 0
            with m.lock:
                m.log.append((m.k, "ERR?"))
            return f"{err}\n"
        cmd = COMMANDS.get(name)
        query = name.endswith("?")
        if cmd is None:
            self.fail("PI_CNTR_UNKNOWN_COMMAND")
            return "\n" if query else None
        try:
            if cmd.wait is not None and m.lockstep:
                cmd.wait(m, args)
            with m.lock:
                m.sync()
                m.log.append((m.k, text))
                answer = cmd.handler(m, args)
                if cmd.triggers:
                    m.command_event("other")
            return answer
        except GCSFault as exc:
            self.error = exc.code
            if exc.detail:
                log.debug("%s -> %s", text[:80], exc)
        except Exception:  # noqa: BLE001 - a defect must not take the controller down
            log.error("command %r failed:\n%s", text[:80], traceback.format_exc())
            self.fail("PI_CNTR_UNKNOWN_ERROR")
        return "\n" if cmd.query else None


class GCSServer:
    """Serve a :class:`VirtualController` over TCP (``with GCSServer(vc, port=0) as srv: srv.port``).

    ``port=0`` picks a free port (``port`` then holds it). ``start()`` returns at once (threads);
    ``serve_forever()`` blocks until ``stop()`` or Ctrl-C.
    """

    def __init__(self, machine: VirtualController, *, host: str = "127.0.0.1", port: int = 50000,
                 max_clients: int = 8, max_line: int = MAX_LINE, send_timeout: float = 10.0):
        self.machine = machine
        self.host = host
        self.port = int(port)
        self.max_clients = int(max_clients)
        self.max_line = int(max_line)
        self.send_timeout = float(send_timeout)
        self._sock: socket.socket | None = None
        self._threads: set[threading.Thread] = set()
        self._conns: set[socket.socket] = set()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.clients_served = 0
        self.clients_refused = 0

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> GCSServer:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, self.port))
        sock.listen(16)
        sock.settimeout(0.2)
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._stop.clear()
        self.machine.start_clock()
        t = threading.Thread(target=self._accept, name="gcs-accept", daemon=True)
        t.start()
        self._accept_thread = t
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._sock is not None:
            self._sock.close()
        self.drop_clients()
        if getattr(self, "_accept_thread", None) is not None:
            self._accept_thread.join(timeout=5)
        for t in list(self._threads):
            t.join(timeout=5)
        self.machine.stop_clock()

    def drop_clients(self) -> None:
        """close every client connection (as a cut cable would); the server goes on accepting"""
        with self._lock:
            conns = list(self._conns)
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def serve_forever(self) -> None:
        if self._sock is None:
            self.start()
        try:
            while not self._stop.wait(0.5):
                pass
        finally:
            self.stop()

    def __enter__(self):
        return self.start() if self._sock is None else self

    def __exit__(self, *exc):
        self.stop()
        return False

    @property
    def n_clients(self) -> int:
        with self._lock:
            return len(self._conns)

    # -- connections ------------------------------------------------------------------------------
    def _accept(self):
        while not self._stop.is_set():
            try:
                conn, addr = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            with self._lock:
                full = len(self._conns) >= self.max_clients
                if not full:
                    self._conns.add(conn)
            if full:
                self.clients_refused += 1
                log.warning("refused %s:%s: %d clients connected already", *addr[:2], self.max_clients)
                conn.close()
                continue
            self.clients_served += 1
            t = threading.Thread(target=self._serve, args=(conn, addr), name=f"gcs-{addr[1]}", daemon=True)
            self._threads.add(t)
            t.start()

    def _serve(self, conn: socket.socket, addr):
        log.info("client %s:%s connected", *addr[:2])
        session = Session(self.machine)
        splitter = LineSplitter(self.max_line)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            while not self._stop.is_set():
                conn.settimeout(0.5)
                try:
                    data = conn.recv(65536)
                except TimeoutError:
                    continue
                if not data:
                    break
                for kind, item in splitter.feed(data):
                    answer = session.handle(kind, item)
                    if answer is not None and not self._send(conn, session, answer):
                        return
        except OSError as exc:
            log.info("client %s:%s: %s", *addr[:2], exc)
        finally:
            with self._lock:
                self._conns.discard(conn)
            try:
                conn.close()
            except OSError:
                pass
            self._threads.discard(threading.current_thread())
            log.info("client %s:%s disconnected", *addr[:2])

    def _send(self, conn, session, answer) -> bool:
        """send an answer (text or a stream of chunks); False when the client is gone or not reading"""
        conn.settimeout(self.send_timeout)
        try:
            if isinstance(answer, str):
                conn.sendall(answer.encode("latin-1", errors="replace"))
                return True
            try:
                for chunk in answer:
                    conn.sendall(chunk)
            except GCSFault as exc:
                session.error = exc.code
                conn.sendall(b"\n")  # end the data block; the client then reads the error with ERR?
            except Exception:  # noqa: BLE001
                log.error("streaming failed:\n%s", traceback.format_exc())
                session.fail("PI_CNTR_UNKNOWN_ERROR")
                conn.sendall(b"\n")
            return True
        except OSError:
            return False


def configure_logging(verbose: bool = False) -> logging.Handler:
    """log the server's events (connections, failures) to stderr; returns the handler (remove it
    from the ``piezostage.gcs`` logger when the server stops)"""
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
    log.addHandler(h)
    log.setLevel(logging.DEBUG if verbose else logging.INFO)
    return h
