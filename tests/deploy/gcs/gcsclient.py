"""A bare-socket GCS client for the tests (no PIPython): send bytes, read answers by GCS's
end-of-answer rule (a line feed not preceded by a space)."""

from __future__ import annotations

import socket
import time


class RawClient:
    """a minimal GCS client on a bare socket: send bytes, read answers by GCS's end-of-answer rule
    (a line feed not preceded by a space)"""

    def __init__(self, port: int, timeout: float = 20.0):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def answer(self) -> str:
        while True:
            j = 0
            while True:
                j = self.buf.find(b"\n", j)
                if j < 0:
                    break
                if j == 0 or self.buf[j - 1:j] != b" ":
                    out, self.buf = self.buf[: j + 1], self.buf[j + 1:]
                    return out.decode("latin-1")
                j += 1
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("server closed the connection")
            self.buf += chunk

    def query(self, text: str) -> str:
        self.send(text.encode("latin-1") + (b"" if len(text) == 1 else b"\n"))
        return self.answer()

    def error(self) -> int:
        return int(self.query("ERR?").strip())

    def close(self) -> None:
        self.sock.close()


def wait_for(cond, timeout=20.0):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True
