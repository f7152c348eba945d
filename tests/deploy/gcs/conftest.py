"""Fixture of the virtual GCS controller tests: a bare-socket GCS client (no PIPython needed); the
controller and server fixtures live in tests/deploy/conftest.py."""

from __future__ import annotations

import pytest

from gcsclient import RawClient


@pytest.fixture
def raw(server):
    clients = []

    def make():
        c = RawClient(server.port)
        clients.append(c)
        return c

    yield make
    for c in clients:
        c.close()
