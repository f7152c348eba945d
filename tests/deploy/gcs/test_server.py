"""The TCP server with a bare-socket client: framing, GCS error numbers, concurrency, bad clients."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from piezostage.deploy.gcs import GCSServer, LineSplitter, VirtualController

from gcsclient import RawClient, wait_for


def test_line_splitter_framing():
    sp = LineSplitter(max_line=16)
    assert sp.feed(b"POS? 1\r\nMOV 1 ") == [("line", "POS? 1")]
    assert sp.pending == 6
    assert sp.feed(b"10\n\x05\x09\x18ERR?\n") == [("line", "MOV 1 10"), ("char", "#5"), ("char", "#9"),
                                                ("char", "#24"), ("line", "ERR?")]
    assert sp.feed(b"x" * 10) == [] and sp.feed(b"y" * 10) == []           # beyond 16 bytes: discarding
    assert sp.feed(b"zz\n*IDN?\n") == [("too_long", 22), ("line", "*IDN?")]
    assert sp.feed(b"A\x05B\n") == [("line", "A\x05B")]                     # a control byte inside a line is text
    assert sp.feed(b"\xff\xfe\n") == [("line", "\xff\xfe")]                 # any byte is Latin-1 text


def test_queries_answers_and_errors(raw):
    c = raw()
    assert c.query("*IDN?").startswith("piezostage")
    assert c.query("CSV?") == "2.0\n"
    assert c.query("\x07") == "\xb1\n"                  # #7: ready
    assert c.query("\x05") == "0\n"                     # #5: nothing moves
    assert c.query("\x09") == "0\n"                     # #9: no wave generator runs
    assert c.query("POS? 1 3").count("=") == 2
    assert c.query("FOO?") == "\n" and c.error() == 2   # unknown query: empty answer, error 2
    c.send(b"FOO 1 2\n")                                # unknown command: no answer, error 2
    assert c.error() == 2
    assert c.query("POS? 9") == "\n" and c.error() == 15
    assert c.error() == 0
    c.send(b"MOV 1 10\n")                               # servo off
    assert c.error() == 5


def test_two_clients_at_once_have_their_own_error_register(raw, server):
    a, b = raw(), raw()
    a.send(b"FOO\n")
    assert b.error() == 0 and a.error() == 2
    failures = []

    def hammer(client, text, check):
        for _ in range(150):
            ans = client.query(text)
            if not check(ans):
                failures.append((text, ans))

    ts = [threading.Thread(target=hammer, args=(a, "POS?", lambda s: s.count("=") == 3)),
          threading.Thread(target=hammer, args=(b, "SVO? 2", lambda s: s == "2=0\n"))]
    for t in ts:
        t.start()
    for t in ts:
        t.join(60)
    assert not failures and server.n_clients == 2


def _alive(port) -> None:
    """a new client gets served"""
    c = RawClient(port, timeout=30)
    try:
        assert c.query("*IDN?").startswith("piezostage")
        assert c.error() == 0
    finally:
        c.close()


def _settle(c: RawClient) -> int | None:
    """end any partial line, then ERR? and *IDN?; the ERR? answer (None: the server dropped us)"""
    try:
        c.send(b"\nERR?\n*IDN?\n")
        prev = None
        for _ in range(10_000):
            ans = c.answer()
            if ans.startswith("piezostage"):
                return int(prev)
            prev = ans
    except (ConnectionError, OSError):
        return None
    raise AssertionError("no *IDN? answer")


def test_fuzz_random_bytes_truncated_commands_huge_lines_disconnects(server):
    """the server answers (or drops the client) and stays up, whatever arrives"""
    rng = np.random.default_rng(1234)
    port = server.port
    valid = [b"MOV 1 10", b"WAV 1 X PNT 1 3 1 2 3", b"DRC 1 1 2", b"SPA? 1 0x0E000200", b"POS? 1 2 3",
             b"SVO 1 1", b"DRR? 1 100 1 2", b"WGO 1 1", b"HLP?", b"SAI? ALL"]
    c = RawClient(port)
    for i in range(60):
        case = i % 6
        if case == 0:     # random bytes, any length, on a kept connection
            c.send(rng.integers(0, 256, int(rng.integers(1, 4096)), dtype=np.uint8).tobytes())
        elif case == 1:   # printable junk lines
            junk = rng.choice(list(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 ?*#.-+&\t"), int(rng.integers(1, 300)))
            c.send(bytes(junk) + b"\n")
        elif case == 2:   # a valid command cut short, then the connection dropped
            cmd = valid[int(rng.integers(len(valid)))]
            d = RawClient(port)
            d.send(cmd[: int(rng.integers(1, len(cmd)))])
            d.close()
        elif case == 3:   # a 1 MB line (with its line feed): error 3, the connection goes on
            c.send(b"WAV 1 X PNT 1 100000 " + b"1.0 " * 262_144 + b"\n")
            assert _settle(c) == 3
            continue
        elif case == 4:   # 1 MB without a line feed, then gone
            d = RawClient(port)
            d.send(b"X" * 1_000_000)
            d.close()
        else:             # reads half a data stream, then gone
            d = RawClient(port)
            for line in (b"DRT 0 4 0\n", b"\x09", b"MOV 1 10\n"):
                d.send(line)
            d.answer()
            d.send(b"DRR? 1 40000 1 2 3\n")
            d.sock.recv(4096)
            d.close()
        err = _settle(c)
        if err is None:   # dropped: allowed, but a new client must be served
            c = RawClient(port)
        _alive(port)
    c.close()
    assert wait_for(lambda: server.n_clients == 0)
    _alive(port)


def test_fuzz_two_clients_at_once(server):
    """two clients send junk at the same time (random bytes, printable junk, 1 MB lines): each is
    answered or dropped, neither thread hangs, and the server serves a third client afterwards"""
    port = server.port
    problems = []

    def fuzz(seed):
        rng = np.random.default_rng(seed)
        c = RawClient(port)
        try:
            for i in range(24):
                case = i % 3
                if case == 0:
                    c.send(rng.integers(0, 256, int(rng.integers(1, 4096)), dtype=np.uint8).tobytes())
                elif case == 1:
                    junk = rng.choice(list(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 ?*#.-+&"), int(rng.integers(1, 300)))
                    c.send(bytes(junk) + b"\n")
                else:
                    c.send(b"DRC 1 1 " + b"2 " * 524_288 + b"\n")
                err = _settle(c)
                if case == 2 and err not in (3, None):
                    problems.append((seed, i, err))
                if err is None:
                    c = RawClient(port)
        except Exception as exc:  # noqa: BLE001 - reported below
            problems.append((seed, repr(exc)))
        finally:
            c.close()

    ts = [threading.Thread(target=fuzz, args=(seed,), daemon=True) for seed in (7, 8)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(240)
    assert not any(t.is_alive() for t in ts), "a fuzzing client hangs"
    assert not problems, problems
    _alive(port)


def test_a_client_that_does_not_read_is_dropped(fresh):
    with GCSServer(fresh, port=0, send_timeout=1.0) as srv:
        c = socket.socket()
        c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        c.connect(("127.0.0.1", srv.port))
        c.settimeout(30)
        try:
            c.sendall(b"HLP?\n" * 5000)       # ~10 MB of answers nobody reads
        except OSError:
            pass
        assert wait_for(lambda: srv.n_clients == 0, timeout=60)
        _alive(srv.port)
        c.close()


def test_connections_beyond_the_limit_are_closed(fresh):
    with GCSServer(fresh, port=0, max_clients=2) as srv:
        a, b = RawClient(srv.port), RawClient(srv.port)
        assert a.query("CSV?") == "2.0\n" and b.query("CSV?") == "2.0\n"
        x = RawClient(srv.port)
        with pytest.raises((ConnectionError, OSError)):
            x.query("CSV?")
        assert srv.clients_refused == 1
        a.close()
        assert wait_for(lambda: srv.n_clients == 1)
        _alive(srv.port)
        b.close()
        x.close()


def test_real_time_clock(pid_gains):
    vc = VirtualController(servo=pid_gains, lockstep=False, seed=0)
    with GCSServer(vc, port=0) as srv:
        c = RawClient(srv.port)
        c.send(b"SVO 1 1\nMOV 1 30\n")
        t0 = time.monotonic()
        assert wait_for(lambda: abs(float(c.query("POS? 1").split("=")[1]) - 30.0) < 1.0, timeout=60)
        wall = time.monotonic() - t0
        assert 0 < vc.t and vc.lag < 1.0          # time passed with no client waiting on it
        assert c.query("ONT? 1") in ("1=1\n", "1=0\n")
        c.close()
    assert wall < 60
